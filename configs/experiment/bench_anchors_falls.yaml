# @package _global_
# Conservative-BPQL to ten seeds on Hopper-v5 and Walker2d-v5 under uniform delays {1..5}
# (a constant delay of 5 for the conservative agent: the setting of the authors' BPQL
# curves in the anchors files), the library's defaults, 100k steps. Seeds 0-4 are the falls
# suite's (bench_falls, the same runs root); these are seeds 5-9.
#   python recipes/train.py -m experiment=bench_anchors_falls
defaults:
  - override /algo: conservative_bpql
  - override /env: hopper
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 100000
progress: false
runs_root: benchmarks/runs/falls

hydra:
  sweeper:
    params:
      seed: range(5,10)
      env: hopper,walker2d
