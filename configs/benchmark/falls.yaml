# Table 1 on Hopper-v5 and Walker2d-v5 (tasks where an agent can fall), 100k steps, 5 seeds.
# The references first (the normalized score needs them), then the SAC-family cells (five
# seeds a process: seeds_per_process), then normal SAC on HalfCheetah-v5 on the same learner
# choices (no episode ends early there: the baseline of the report's "Where episodes end
# early"; the defaults_rerun suite's cell, 3 seeds), then DC/AC, one seed a process.
#   python benchmarks/learning/sweep.py --suite falls
# The report (report.py, the cpu_scale suite's tables with `suite: falls`) reads them.
seeds_per_process: 5
blocks:
  - - {experiment: bench_falls_reference, only: {algo: sac}}       # stacks its seeds
    - {experiment: bench_falls_reference, only: {algo: random}}
  - [bench_falls]
  - [{experiment: bench_defaults_table1_half_cheetah, only: {algo: normal_sac}}]
  - [bench_falls_dcac]
