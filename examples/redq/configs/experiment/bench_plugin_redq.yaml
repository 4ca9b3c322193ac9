# @package _global_
# conservative-REDQ (an agent defined outside the library) beside conservative-BPQL: both on the
# conservative agent, InvertedPendulum-v5, uniform delays {1..5}, 30k steps, the library's
# defaults, 3 seeds.
#   python recipes/train.py -cd examples/redq/configs -m experiment=bench_plugin_redq
defaults:
  - override /env: inverted_pendulum
  - override /delay: uniform

delay:
  low: 1
  high: 5
total_frames: 30000
progress: false
runs_root: benchmarks/runs/plugin_redq

hydra:
  sweeper:
    params:
      algo: conservative_redq,conservative_bpql
      seed: 0,1,2
