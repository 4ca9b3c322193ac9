# @package _global_
# Table 1's DC/AC row at CPU scale: HalfCheetah-v5, uniform random delays on
# {1..5}, 100k steps, next to the cells of bench_table1_half_cheetah.
#   python recipes/train.py -m experiment=bench_dcac_half_cheetah hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /algo: dcac
  - override /env: half_cheetah
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 100000
progress: false
runs_root: benchmarks/runs/cpu_scale

# DC/AC's code's temperature: α fixed at 0.2 (its entropy_scale 1 over reward_scale 5).
fixed_alpha: true

hydra:
  sweeper:
    params:
      seed: 0,1,2
