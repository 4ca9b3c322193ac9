# @package _global_
# Table 3 at CPU scale: VDPO under the constant delay Δmax and conservative-VDPO
# under the random delays, beside BPQL and conservative-BPQL in the same cells:
# HalfCheetah-v5, uniform random delays on {1..5}, 100k steps.
#   python recipes/train.py -m experiment=bench_vdpo_half_cheetah hydra/launcher=local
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
      # VDPO (constant Δmax) last: at a fixed seed it repeats conservative-VDPO's computation
      algo: conservative_vdpo,vdpo
