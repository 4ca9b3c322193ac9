# @package _global_
# Figure 3 at CPU scale: InvertedPendulum-v5 under Poisson(μ) delays truncated to
# {0..10} (Δmax = 10), μ in {1, 3, 5, 7, 9}, 30k steps, the paper's hyperparameters. The
# normal agent is normal-BPQL: the same learner as conservative-BPQL (actor on x_t, beta
# critic on s_t), with the normal agent's usage rule (Definition 1) and its variable-length
# x_t padded to Δmax plus its age, so that only the usage rule differs.
#   python recipes/train.py -m experiment=bench_fig3_inverted_pendulum hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: inverted_pendulum
  - override /delay: truncated_poisson

delay:
  max_delay: 10
total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      delay.rate: 1.0,3.0,5.0,7.0,9.0
      algo: conservative_bpql,normal_bpql
