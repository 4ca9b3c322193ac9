# DC/AC on the library's defaults on Hopper-v5 at Δmax 5, five seeds: the same learner
# choices as conservative-BPQL's cell of the falls suite.
#   python benchmarks/learning/sweep.py --suite dcac_defaults
seeds_per_process: 5
blocks:
  - [bench_falls_dcac_defaults]
