# Ten seeds of conservative-BPQL on HalfCheetah-v5 to 60k steps, beside the authors' BPQL
# curves (benchmarks/results/learning/anchors): two processes of five stacked seeds on two cores.
#   python benchmarks/learning/sweep.py --suite early_return
seeds_per_process: 5
blocks:
  - [bench_early_return_half_cheetah]
