# @package _global_
# DC/AC's cells of the Hopper-v5 and Walker2d-v5 rows (bench_falls), one seed a process; its
# fixed temperature as in its authors' code.
#   python recipes/train.py -m experiment=bench_falls_dcac
defaults:
  - override /algo: dcac
  - override /env: hopper
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 100000
progress: false
runs_root: benchmarks/runs/falls
fixed_alpha: true

hydra:
  sweeper:
    params:
      seed: range(0,5)
      env: hopper,walker2d
      delay.high: 5,10
