# The learner-choice ablation (configs/experiment/bench_sample_efficiency.yaml), seed by seed:
# every variant's seed 0 before any seed 1. Today's defaults come last: the committed
# Table 1 runs (BPQL, constant 5, seeds 0-2) already hold them, so their re-runs here
# check that those runs are reproduced rather than add a new measurement.
#   python benchmarks/learning/sweep.py --suite sample_efficiency
blocks:
  - - experiment: bench_sample_efficiency
      only: {variant: [authors, orthogonal_temperature, temperature, orthogonal]}
  - [bench_sample_efficiency]
