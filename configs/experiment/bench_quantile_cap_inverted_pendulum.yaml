# @package _global_
# The quantile experiment's baseline: conservative-BPQL capped at the true maximum (Δ = 30)
# under the same log-normal delays. See bench_quantile_inverted_pendulum.yaml.
defaults:
  - override /env: inverted_pendulum
  - override /delay: lognormal

total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

# The cpu_scale suite ran on the paper's Table 4 learner choices (train.yaml's defaults
# now follow BPQL's code): pinned, so that its remaining jobs match its finished ones.
init: default
alpha_init: 0.2
temperature_loss: log_alpha
update_order: joint

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: conservative_bpql
