# The DC/AC rows of Table 1, alone: their cells belong to cpu_scale (which lists the same
# experiments), so point the results there:
#   python benchmarks/learning/sweep.py --suite dcac_rows \
#       --results-root benchmarks/results/learning/cpu_scale
blocks:
  - [bench_dcac_inverted_pendulum]
  - [bench_dcac_target_inverted_pendulum]
  - [bench_dcac_half_cheetah]
