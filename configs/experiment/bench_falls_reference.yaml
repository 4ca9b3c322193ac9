# @package _global_
# The delay-free SAC and random-policy references of the Hopper-v5 and Walker2d-v5 rows, for
# the normalized score.
#   python recipes/train.py -m experiment=bench_falls_reference
defaults:
  - override /env: hopper
  - override /delay: none

total_frames: 100000
progress: false
runs_root: benchmarks/runs/falls

hydra:
  sweeper:
    params:
      seed: range(0,5)
      env: hopper,walker2d
      algo: sac,random
