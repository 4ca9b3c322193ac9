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
  - [bench_dcac_inverted_pendulum]                          # issue 18, Table 1's DC/AC rows
  - [bench_dcac_target_inverted_pendulum]                   # issue 18, the authors' recursion
  - [bench_dcac_half_cheetah]
  - [bench_vdpo_inverted_pendulum]                          # issue 18, Table 3 (VDPO)
  - [bench_vdpo_half_cheetah]
# Jobs that differ only in an algo of one group start together, one per core, so that each
# runs beside the other alone: Figure 5 compares BPQL's wall-clock with conservative-BPQL's
# (issue 4: "same machine, same run"). Each pair is queued where its last job (BPQL) was.
together: [[conservative_bpql, bpql]]
# What benchmarks/learning/report.py reads from the finished runs: which cells make each table
# (by env, step budget and delay config name), Figure 3's rates and the quantile experiment.
report:
  seeds: 3                  # per cell (the paper's protocol has 5)
  tables:
    - title: "Table 1 at CPU scale: HalfCheetah-v5, uniform delays {1..5}, 100k steps"
      slug: table1_half_cheetah
      env: HalfCheetah-v5
      frames: 100000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, bpql, conservative_sac, normal_sac,
                                   freeze_bpql, delayed_sac_normal, delayed_sac_conservative,
                                   state_augmentation_mlp, dcac, conservative_vdpo, vdpo]
      experiments: [bench_table1_half_cheetah, bench_reference_half_cheetah,
                    bench_other_agents_half_cheetah, bench_dcac_half_cheetah,
                    bench_vdpo_half_cheetah]
    - title: "Table 1 at CPU scale: InvertedPendulum-v5, uniform delays {1..5}, 30k steps"
      slug: table1_inverted_pendulum_d5
      env: InvertedPendulum-v5
      frames: 30000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, bpql, conservative_sac, normal_sac, freeze_bpql,
               delayed_sac_normal, delayed_sac_conservative, state_augmentation_mlp, dcac,
               dcac_rlrd, conservative_vdpo, vdpo]
      experiments: [bench_table1_inverted_pendulum delay.high=5, bench_reference_inverted_pendulum,
                    bench_other_agents_inverted_pendulum, bench_dcac_inverted_pendulum delay.high=5,
                    bench_dcac_target_inverted_pendulum, bench_vdpo_inverted_pendulum delay.high=5]
    - title: "Table 1 at CPU scale: InvertedPendulum-v5, uniform delays {1..10}, 30k steps"
      slug: table1_inverted_pendulum_d10
      env: InvertedPendulum-v5
      frames: 30000
      max_delay: 10
      delay: uniform1-10
      agents: [conservative_bpql, bpql, conservative_sac, normal_sac, dcac, conservative_vdpo,
               vdpo]
      experiments: [bench_table1_inverted_pendulum delay.high=10, bench_reference_inverted_pendulum,
                    bench_dcac_inverted_pendulum delay.high=10,
                    bench_vdpo_inverted_pendulum delay.high=10]
    - title: "Table 1 at CPU scale: InvertedPendulum-v5, uniform delays {1..20}, 30k steps"
      slug: table1_inverted_pendulum_d20
      env: InvertedPendulum-v5
      frames: 30000
      max_delay: 20
      delay: uniform1-20
      agents: [conservative_bpql, bpql, conservative_sac, normal_sac]
      experiments: [bench_table1_inverted_pendulum delay.high=20, bench_reference_inverted_pendulum]
  fig3:
    env: InvertedPendulum-v5
    frames: 30000
    max_delay: 10
    rates: [1.0, 3.0, 5.0, 7.0, 9.0]
    agents: [conservative_bpql, normal_bpql]   # the conservative agent first
    table1_delay: uniform1-10                  # Table 1's cell at the same Δmax
    experiment: bench_fig3_inverted_pendulum
  quantile:
    env: InvertedPendulum-v5
    frames: 30000
    delay: lognormal1.0-0.75-cap30
    process: {mu: 1.0, sigma: 0.75, cap: 30}
    quantiles: [0.9, 0.95, 0.99]
    experiments: [bench_quantile_cap_inverted_pendulum, bench_quantile_inverted_pendulum]
  # Cells measured again after a change to their agent; the earlier runs are kept under
  # benchmarks/results/learning/<root>/runs and shown beside the current ones.
  superseded:
    - root: superseded/dcac_on_time_terminal
      reason: >-
        DC/AC's cells were measured again after two changes. Its target now stops before a
        terminal step that the resampled actions could have changed (the earlier runs used
        the behaviour policy's fall, and the rewards flushed with it, in the target), and a
        training segment's cut is stored as a truncation, so that no replayed sub-trajectory
        joins two episodes. HalfCheetah-v5 has no terminal steps, so only the second change
        could reach its DC/AC cell, through the sub-trajectories that began within Δmax - 1
        steps of a segment's end (about 4 in 5000 starts): that cell keeps its earlier runs.
