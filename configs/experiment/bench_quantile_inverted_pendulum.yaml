# @package _global_
# The quantile cut-off (Appendix A.2): quantised log-normal delays (μ 1.0, σ 0.75,
# capped at 30: a long tail), InvertedPendulum-v5, 30k steps. Conservative-BPQL with a
# pseudo-maximum at the 0.9, 0.95 and 0.99 quantiles (late states reuse the last one)
# against the cap at the true maximum (plain conservative-BPQL, Δ = 30).
#   python recipes/train.py -m experiment=bench_quantile_inverted_pendulum hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: inverted_pendulum
  - override /delay: lognormal
  - override /algo: conservative_bpql_quantile

total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo.max_delay_quantile: 0.9,0.95,0.99
