# @package _global_
# The early-return question at ten seeds: conservative-BPQL on HalfCheetah-v5 under uniform
# delays {1..5} (the conservative agent makes it a constant delay of 5, the setting of the
# authors' BPQL curves in the anchors file), the library's defaults, 60k steps. The report
# sets its evaluations at 20k..40k and its AUC to 40k beside the authors' code's.
#   python recipes/train.py -m experiment=bench_early_return_half_cheetah
defaults:
  - override /algo: conservative_bpql
  - override /env: half_cheetah
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 60000
progress: false
runs_root: benchmarks/runs/early_return

hydra:
  sweeper:
    params:
      seed: range(0,10)
