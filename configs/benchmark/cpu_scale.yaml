# The CPU-scale learning benchmark (issues 4 and 6), in the order benchmarks/learning/sweep.py
# runs it. Each block is a list of Hydra multirun experiments (configs/experiment/*.yaml);
# within a block the jobs run seed by seed, so the first seed of every cell finishes
# before the second seed of any. An entry may take part of a multirun
# ({experiment: name, only: {key: [values]}}); a job listed twice runs in its first block.
# Each experiment also runs alone with
#   python recipes/train.py -m experiment=<name> hydra/launcher=local
#
# Order (session 5): issue 6's required cells (InvertedPendulum, 24 runs, about 6.5 core-h)
# come before the rest of issue 4's (about 20 core-h), shortest first, so that one issue can
# close sooner; both finish at the same time either way. The Table 1 InvertedPendulum cells
# at Δmax 5 and the delay-free references come with them, since issue 6's rows are read
# against those.
blocks:
  # issue 4, Table 1 HalfCheetah, seeds 0 and 1 (done or in flight when the order changed)
  - - {experiment: bench_table1_half_cheetah, only: {seed: [0, 1]}}
    - {experiment: bench_reference_half_cheetah, only: {seed: [0, 1]}}
  # issue 4, Table 1 InvertedPendulum at Δmax 5, and its references: issue 6's baselines
  - - {experiment: bench_table1_inverted_pendulum, only: {delay.high: 5}}
    - bench_reference_inverted_pendulum
  - [bench_other_agents_inverted_pendulum]                                    # issue 6
  - [bench_quantile_cap_inverted_pendulum, bench_quantile_inverted_pendulum]  # issue 6, A.2
  - [bench_table1_half_cheetah, bench_reference_half_cheetah]     # issue 4, Table 1: seed 2
  - [bench_table1_inverted_pendulum]                    # issue 4, Table 1: Δmax 10 and 20
  - [bench_fig3_inverted_pendulum]                                            # issue 4, Figure 3
  - [bench_other_agents_half_cheetah]                                         # issue 6
# Jobs that differ only in an algo of one group start together, one per core, so that each
# runs beside the other alone: Figure 5 compares BPQL's wall-clock with conservative-BPQL's
# (issue 4: "same machine, same run"). Each pair is queued where its last job (BPQL) was.
together: [[conservative_bpql, bpql]]
