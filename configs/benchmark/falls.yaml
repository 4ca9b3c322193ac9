# Table 1 on Hopper-v5 and Walker2d-v5 (tasks where an agent can fall), 100k steps, 5 seeds.
# The references first (the normalized score needs them), then every Hopper-v5 cell (the
# SAC family, then DC/AC), then normal SAC on HalfCheetah-v5 under the same delays and
# learner choices (no episode ends early there: the baseline of the report's "Where episodes
# end early"), then Walker2d-v5's cells: a sweep that stops part way leaves one task whole,
# with all its verdicts, rather than two tasks half done.
#   python benchmarks/learning/sweep.py --suite falls
# The report (report.py, the cpu_scale suite's tables with `suite: falls`) reads them.
# Two seeds a process: DC/AC's seed at 0.88x (Δmax 5) and 0.79x (Δmax 10) of its single-seed
# update time (benchmarks/results/dcac_seeds.md; five seeds save little more), and a process
# of two SAC-family seeds took 1.5 h on a 2-core machine (five: 2.5 to 2.9 h), so a machine that
# stops loses less.
seeds_per_process: 2
blocks:
  - - {experiment: bench_falls_reference, only: {algo: sac}}       # stacks its seeds
    - {experiment: bench_falls_reference, only: {algo: random}}
  - [{experiment: bench_falls, only: {env: hopper}}]
  - [{experiment: bench_falls_dcac, only: {env: hopper}}]
  - [bench_falls_half_cheetah]
  - [bench_falls]                                                   # Walker2d-v5's, the rest
  - [bench_falls_dcac]
