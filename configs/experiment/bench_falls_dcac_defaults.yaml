# @package _global_
# DC/AC on Hopper-v5 at Δmax 5 on the library's defaults (orthogonal initialisation, the
# sequential critic-then-actor update, α learned from α₀ = 1 with the α (log π + H̄) loss):
# the learner choices of the SAC family's cells, so that DC/AC against conservative-BPQL
# compares algorithms and not settings. bench_falls_dcac runs DC/AC on its authors' choices.
#   python recipes/train.py -m experiment=bench_falls_dcac_defaults
defaults:
  - override /algo: dcac
  - override /env: hopper
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 100000
progress: false
runs_root: benchmarks/runs/dcac_defaults

hydra:
  sweeper:
    params:
      seed: range(0,5)
