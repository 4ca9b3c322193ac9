# @package _global_
# Normal SAC on HalfCheetah-v5, where no episode ends early, under the Hopper-v5 and
# Walker2d-v5 rows' delays (uniform {1..Δmax}, Δmax 5 and 10), 100k steps, 5 seeds, on the
# same learner choices (the library's defaults): the baseline of the report's "Where
# episodes end early".
#   python recipes/train.py -m experiment=bench_falls_half_cheetah
defaults:
  - override /algo: normal_sac
  - override /env: half_cheetah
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
      delay.high: 5,10
