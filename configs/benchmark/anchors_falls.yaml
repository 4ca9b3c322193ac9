# Conservative-BPQL beside the authors' BPQL code on the tasks that fall: seeds 5-9 of the
# falls suite's Hopper-v5 and Walker2d-v5 cells at Δmax 5 (the falls results root holds
# seeds 0-4), five stacked seeds a process.
#   python benchmarks/learning/sweep.py --suite anchors_falls --results-root benchmarks/results/learning/falls
seeds_per_process: 5
blocks:
  - [{experiment: bench_anchors_falls, only: {env: hopper}}]
  - [{experiment: bench_anchors_falls, only: {env: walker2d}}]
