# @package _global_
# The references of Table 1 at CPU scale: delay-free SAC and the random policy on
# HalfCheetah-v5 (no delay), 100k steps, the paper's hyperparameters.
#   python recipes/train.py -m experiment=bench_reference_half_cheetah hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: half_cheetah
  - override /delay: none

total_frames: 100000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: sac,random
