# @package _global_
# The quantile experiment's baseline: conservative-BPQL capped at the true maximum (Δ = 30)
# under the same log-normal delays. See bench_quantile_inverted_pendulum.yaml.
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: inverted_pendulum
  - override /delay: lognormal

total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: conservative_bpql
