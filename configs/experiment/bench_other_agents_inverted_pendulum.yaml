# @package _global_
# The paper's other agents on InvertedPendulum-v5, uniform delays {1..5}, 30k
# steps, the paper's hyperparameters: rows added to Table 1 at CPU scale.
#   python recipes/train.py -m experiment=bench_other_agents_inverted_pendulum hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: inverted_pendulum
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: freeze_bpql,delayed_sac_normal,delayed_sac_conservative,state_augmentation_mlp
