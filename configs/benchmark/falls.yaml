# Table 1 on Hopper-v5 and Walker2d-v5 (tasks where an agent can fall), 100k steps, 5 seeds.
# The references first (the normalized score needs them), then the SAC-family cells, then
# normal SAC on HalfCheetah-v5 under the same delays and learner choices (no episode ends
# early there: the baseline of the report's "Where episodes end early"), then DC/AC.
#   python benchmarks/learning/sweep.py --suite falls
# The report (report.py, the cpu_scale suite's tables with `suite: falls`) reads them.
# Two seeds a process: on one thread, processes of 2 and of 5 stacked seeds train at 78.1 and
# 79.5 seed-steps/s (benchmarks/results/train_throughput_seeds.md, 256x256), and a process of
# two ends in under an hour on a 2-core machine, so a machine that stops loses less.
seeds_per_process: 2
blocks:
  - - {experiment: bench_falls_reference, only: {algo: sac}}       # stacks its seeds
    - {experiment: bench_falls_reference, only: {algo: random}}
  - [bench_falls]
  - [bench_falls_half_cheetah]
  - [bench_falls_dcac]
