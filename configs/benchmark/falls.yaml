# Table 1 on Hopper-v5 and Walker2d-v5 (tasks where an agent can fall), 100k steps, 5 seeds.
# The references first (the normalized score needs them), then the SAC-family cells (five
# seeds a process: seeds_per_process), then normal SAC on HalfCheetah-v5 under the same
# delays and learner choices (no episode ends early there: the baseline of the report's
# "Where episodes end early"), then DC/AC, five seeds a process as well.
#   python benchmarks/learning/sweep.py --suite falls
# The report (report.py, the cpu_scale suite's tables with `suite: falls`) reads them.
seeds_per_process: 5
blocks:
  - - {experiment: bench_falls_reference, only: {algo: sac}}       # stacks its seeds
    - {experiment: bench_falls_reference, only: {algo: random}}
  - [bench_falls]
  - [bench_falls_half_cheetah]
  - [bench_falls_dcac]
