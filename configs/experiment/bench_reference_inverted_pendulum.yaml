# @package _global_
# The references for InvertedPendulum-v5 at CPU scale: delay-free SAC and the random
# policy (no delay), 30k steps, the paper's hyperparameters.
#   python recipes/train.py -m experiment=bench_reference_inverted_pendulum hydra/launcher=local
defaults:
  - override /env: inverted_pendulum
  - override /delay: none

total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

# The cpu_scale suite ran on the paper's Table 4 learner choices (train.yaml's defaults
# now follow BPQL's code): pinned, so that its remaining jobs match its finished ones.
init: default
alpha_init: 0.2
temperature_loss: log_alpha
update_order: joint

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: sac,random
