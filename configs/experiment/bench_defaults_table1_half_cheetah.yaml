# @package _global_
# Table 1 at CPU scale on HalfCheetah-v5 (uniform delays {1..5}, 100k steps) and
# (bench_defaults_reference_half_cheetah) its delay-free reference, re-run on the learner defaults that the sample-efficiency
# ablation chose (train.yaml). The report sets each cell beside the same cell of the
# cpu_scale suite, which ran on the paper's Table 4 defaults.
#   python recipes/train.py -m experiment=bench_defaults_table1_half_cheetah hydra/launcher=local
defaults:
  - override /env: half_cheetah
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 100000
progress: false
runs_root: benchmarks/runs/defaults_rerun
# The conservative agents simulate and check every arrival, so that BPQL's identity with
# conservative-BPQL is measured (each result file records it as arrivals_simulated)
check_arrivals: true

hydra:
  sweeper:
    params:
      seed: 0,1,2
      # BPQL (constant Δmax) last: at a fixed seed it repeats conservative-BPQL's computation
      algo: conservative_bpql,conservative_sac,normal_sac,bpql
