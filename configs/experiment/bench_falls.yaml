# @package _global_
# Table 1 on tasks where an agent can fall: Hopper-v5 and Walker2d-v5 under uniform delays
# {1..Δmax}, Δmax 5 and 10, 100k steps, 5 seeds, the library's defaults.
#   python recipes/train.py -m experiment=bench_falls
defaults:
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
      seed: range(0,5)
      env: hopper,walker2d
      delay.high: 5,10
      algo: conservative_bpql,conservative_sac,normal_sac
