# @package _global_
# Table 1 at CPU scale: HalfCheetah-v5, uniform random delays on {1..5}
# (the paper's support Λ = {1, ..., Δmax}), 100k steps, the paper's hyperparameters
# (train.yaml: 256x256, one update a step). A Hydra multirun on its own:
#   python recipes/train.py -m experiment=bench_table1_half_cheetah hydra/launcher=local
# or, with the other blocks and no barrier between them: python benchmarks/learning/sweep.py
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: half_cheetah
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 100000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      seed: 0,1,2
      # BPQL (constant Δmax) last: at a fixed seed it repeats conservative-BPQL's computation
      # exactly (Proposition 3.1), so each seed of the other cells comes before it
      algo: conservative_bpql,conservative_sac,normal_sac,bpql
