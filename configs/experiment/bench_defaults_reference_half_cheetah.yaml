# @package _global_
# Delay-free SAC on HalfCheetah-v5, 100k steps, on the learner defaults the
# sample-efficiency ablation chose (the random policy learns nothing: cpu_scale's stands).
#   python recipes/train.py -m experiment=bench_defaults_reference_half_cheetah hydra/launcher=local
defaults:
  - override /env: half_cheetah
  - override /delay: none

total_frames: 100000
progress: false
runs_root: benchmarks/runs/defaults_rerun

hydra:
  sweeper:
    params:
      seed: 0,1,2
      algo: sac
