# A SLURM cluster through submitit (pip install -e .[slurm]):
#   python recipes/train.py -m hydra/launcher=slurm hydra.launcher.partition=cpu \
#       algo=bpql,conservative_bpql seed=0,1,2,3,4
# Each run is one array task; a killed or preempted task resumes from its checkpoint when
# the sweep is launched again, and finished runs are skipped. Adjust partition, time and
# memory to the cluster; one 1M-step HalfCheetah run needs about 600 MB of replay buffer.
defaults:
  - submitit_slurm

partition: null
timeout_min: 1440
cpus_per_task: 2
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 8
nodes: 1
array_parallelism: 64
setup: []
