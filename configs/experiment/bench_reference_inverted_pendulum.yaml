# @package _global_
# The references for InvertedPendulum-v5 at CPU scale: delay-free SAC and the random
# policy (no delay), 30k steps, the paper's hyperparameters.
#   python recipes/train.py -m experiment=bench_reference_inverted_pendulum hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: inverted_pendulum
  - override /delay: none

total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: sac,random
