# @package _global_
# Table 1's DC/AC rows at CPU scale: InvertedPendulum-v5, uniform random delays on
# {1..Δmax} with Δmax in {5, 10}, 30k steps, next to the cells of bench_table1_inverted_pendulum.
#   python recipes/train.py -m experiment=bench_dcac_inverted_pendulum hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /algo: dcac
  - override /env: inverted_pendulum
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

# DC/AC's code's temperature: α fixed at 0.2 (its entropy_scale 1 over reward_scale 5).
fixed_alpha: true

hydra:
  sweeper:
    params:
      delay.high: 5,10
      seed: 0,1,2
