# @package _global_
# Table 1 at CPU scale, second part: InvertedPendulum-v5, uniform random delays on
# {1..Δmax} with Δmax in {5, 10, 20}, 30k steps, the paper's hyperparameters.
#   python recipes/train.py -m experiment=bench_table1_inverted_pendulum hydra/launcher=local
defaults:
  - /learner: table4   # the suite's learner choices (configs/learner/table4.yaml)
  - override /env: inverted_pendulum
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 30000
progress: false
runs_root: benchmarks/runs/cpu_scale

hydra:
  sweeper:
    params:
      delay.high: 5,10,20
      seed: 0,1,2
      # BPQL (constant Δmax) last: at a fixed seed it repeats conservative-BPQL's computation
      # exactly (Proposition 3.1), so each seed of the other cells comes before it
      algo: conservative_bpql,conservative_sac,normal_sac,bpql
