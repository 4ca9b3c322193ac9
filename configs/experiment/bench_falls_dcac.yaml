# @package _global_
# DC/AC's cells of the Hopper-v5 and Walker2d-v5 rows (bench_falls), on
# its authors' code's learner choices where the train defaults differ from them: PyTorch's
# default initialisation, one summed optimiser step and α fixed at 0.2 (its entropy_scale 1
# over reward_scale 5). Table 4's file holds the first two and α₀ = 0.2, which
# fixed_alpha keeps; the train defaults' α₀ = 1 would fix α at 1. The same choices as the
# DC/AC cells of the HalfCheetah-v5 and InvertedPendulum-v5 tables.
#   python recipes/train.py -m experiment=bench_falls_dcac
defaults:
  - /learner: table4   # configs/learner/table4.yaml: init default, α₀ 0.2, joint step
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
