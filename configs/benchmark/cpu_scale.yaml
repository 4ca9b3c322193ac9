# The CPU-scale learning benchmark, in the order benchmarks/learning/sweep.py runs it. Each
# block is a list of Hydra multirun experiments (configs/experiment/*.yaml), run one after
# the other; an entry may take part of a multirun ({experiment: name, only: {key: [values]}})
# and a job listed twice runs in its first block. Each experiment also runs alone with
#   python recipes/train.py -m experiment=<name> hydra/launcher=local
blocks:
  - - {experiment: bench_table1_half_cheetah, only: {seed: [0, 1]}}
    - {experiment: bench_reference_half_cheetah, only: {seed: [0, 1]}}
  - - {experiment: bench_table1_inverted_pendulum, only: {delay.high: 5}}
    - bench_reference_inverted_pendulum
  - [bench_other_agents_inverted_pendulum]
  - [bench_quantile_cap_inverted_pendulum, bench_quantile_inverted_pendulum]   # Appendix A.2
  - [bench_table1_half_cheetah, bench_reference_half_cheetah]
  - [bench_table1_inverted_pendulum]
  - [bench_fig3_inverted_pendulum]                                             # Figure 3
  - [bench_other_agents_half_cheetah]
  - [bench_dcac_inverted_pendulum]
  - [bench_dcac_target_inverted_pendulum]                 # DC/AC with its code's target
  - [bench_dcac_half_cheetah]
  - [bench_vdpo_inverted_pendulum]                        # Table 3 (VDPO)
  - [bench_vdpo_half_cheetah]
# What benchmarks/learning/report.py reads from the finished runs: which cells make each table
# (by env, step budget and delay config name), the comparisons, Figure 3's rates, the
# quantile experiment and the other suites it sets beside these.
report:
  # The comparisons the paper makes, within each table, where both cells hold runs: P(X > Y)
  # on the final return and on the AUC. `each` stands for every other agent of the table.
  comparisons:
    - [conservative_bpql, each]
    - [bpql, conservative_bpql]
    - [dcac_rlrd, dcac]
  # Our conservative-BPQL (uniform {1..Δmax} delays, so a constant delay Δmax under the
  # conservative agent) beside the authors' BPQL code at the same constant delay, per task:
  # the early return (every run that reached 40k), the AUC to `frames` and, where both ran
  # the whole budget, the final return. Each anchors file holds the authors' curves, one per
  # seed, with how the code was run.
  authors:
    - env: HalfCheetah-v5
      max_delay: 5
      suite: early_return
      agent: conservative_bpql
      delay: uniform1-5
      frames: 40000
      measures: [early, auc]
      anchors: [benchmarks/results/learning/anchors/bpql_authors_halfcheetah_delay5.json]
    - env: Hopper-v5
      max_delay: 5
      suite: falls
      agent: conservative_bpql
      delay: uniform1-5
      frames: 100000
      measures: [early, auc, final_window]
      anchors: [benchmarks/results/learning/anchors/bpql_authors_hopper_delay5.json]
    - env: Walker2d-v5
      max_delay: 5
      suite: falls
      agent: conservative_bpql
      delay: uniform1-5
      frames: 100000
      measures: [early, auc, final_window]
      anchors: [benchmarks/results/learning/anchors/bpql_authors_walker2d_delay5.json]
  # DC/AC on two sets of learner choices beside conservative-BPQL and conservative-SAC on
  # one of them, so that each comparison changes one thing: the algorithm, or DC/AC's
  # learner choices. The report reads what differs from the runs' records.
  apart:
    title: DC/AC, algorithm and learner choices apart
    env: Hopper-v5
    max_delay: 5
    delay: uniform1-5
    frames: 100000
    measures: [early, auc, final_window]
    cells:
      dcac_defaults: {suite: dcac_defaults, agent: dcac, label: "the library's defaults"}
      dcac_own: {suite: falls, agent: dcac, label: "its authors' code's choices"}
      conservative_bpql: {suite: falls, agent: conservative_bpql, label: "the library's defaults"}
      conservative_sac: {suite: falls, agent: conservative_sac, label: "the library's defaults"}
    comparisons:   # [X, Y]: P(X > Y)
      - [conservative_bpql, dcac_defaults]
      - [conservative_sac, dcac_defaults]
      - [dcac_defaults, dcac_own]
  # BPQL's code's choices one at a time (constant delay 5, 60k steps). The variant `today`
  # (the paper's Table 4 choices) is read off Table 1's BPQL runs (`baseline`), cut at 60k.
  ablation:
    suite: sample_efficiency
    frames: 60000
    baseline: {agent: bpql, env: HalfCheetah-v5, delay: uniform1-5, total_frames: 100000}
    variants:
      today: "Table 4's choices (default init, α₀ 0.2, log-α loss, joint step)"
      orthogonal: orthogonal init
      temperature: "α₀ = 1 and the α loss (BPQL's code's temperature)"
      orthogonal_temperature: orthogonal init + BPQL's code's temperature
      authors: all of BPQL's code's choices (+ critic step first)
  # Table 1's HalfCheetah cells again on the library's defaults (train.yaml), beside the
  # same cells on Table 4's choices, at the seeds both hold.
  rerun:
    suite: defaults_rerun
    table: table1_half_cheetah
  # The paper's full protocol, for its cost at the measured speed: its tasks, delayed agents
  # and Δmax values, the delay-free and random references, and its seeds.
  protocol: {tasks: 6, delayed_agents: 5, max_delays: 3, references: 2, seeds: 5}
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
    # Tasks that fall (a suite of their own: python benchmarks/learning/sweep.py --suite falls
    # --seeds-per-process 5), on the library's defaults, 5 seeds
    - title: "Table 1 at CPU scale: Hopper-v5, uniform delays {1..5}, 100k steps"
      slug: table1_hopper_d5
      suite: falls
      env: Hopper-v5
      frames: 100000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, conservative_sac, normal_sac, dcac]
      experiments: [bench_falls, bench_falls_reference, bench_falls_dcac]
    - title: "Table 1 at CPU scale: Hopper-v5, uniform delays {1..10}, 100k steps"
      slug: table1_hopper_d10
      suite: falls
      env: Hopper-v5
      frames: 100000
      max_delay: 10
      delay: uniform1-10
      agents: [conservative_bpql, conservative_sac, normal_sac, dcac]
      experiments: [bench_falls, bench_falls_reference, bench_falls_dcac]
    - title: "Table 1 at CPU scale: Walker2d-v5, uniform delays {1..5}, 100k steps"
      slug: table1_walker2d_d5
      suite: falls
      env: Walker2d-v5
      frames: 100000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, conservative_sac, normal_sac, dcac]
      experiments: [bench_falls, bench_falls_reference, bench_falls_dcac]
    - title: "Table 1 at CPU scale: Walker2d-v5, uniform delays {1..10}, 100k steps"
      slug: table1_walker2d_d10
      suite: falls
      env: Walker2d-v5
      frames: 100000
      max_delay: 10
      delay: uniform1-10
      agents: [conservative_bpql, conservative_sac, normal_sac, dcac]
      experiments: [bench_falls, bench_falls_reference, bench_falls_dcac]
    # An agent defined outside the library (examples/td3_bpql), run as a cell like ours
    # beside conservative-BPQL (the plugin_td3_bpql suite, on the library's defaults)
    - title: "An agent from its own file: TD3-BPQL on InvertedPendulum-v5, uniform delays {1..5}, 30k steps"
      slug: plugin_td3_bpql
      suite: plugin_td3_bpql
      env: InvertedPendulum-v5
      frames: 30000
      max_delay: 5
      delay: uniform1-5
      agents: [conservative_bpql, conservative_td3_bpql]
      references: cpu_scale     # the random policy and delay-free SAC of Table 1's cell
      experiments: ["bench_plugin_td3_bpql -cd examples/td3_bpql/configs"]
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
  # Where episodes end early (a fall ends a Hopper, Walker2d or InvertedPendulum episode; a
  # HalfCheetah episode always runs its 1000 steps): per task, the normal agent's normalized
  # final score beside the conservative agent's and both agents' steps per training episode;
  # and P(the normal agent's normalized score on the baseline task > on this task), under
  # the row's delays, on the row's learner choices, at the baseline's step budget.
  ends_early:
    agent: normal_sac
    against: conservative_bpql
    baseline: {env: HalfCheetah-v5, frames: 100000}
    tables: [table1_inverted_pendulum_d5, table1_hopper_d5, table1_walker2d_d5,
             table1_inverted_pendulum_d10, table1_hopper_d10, table1_walker2d_d10]
  # Superseded variants of an agent: their runs are kept under
  # benchmarks/results/learning/<root>/runs and shown beside the current agent's.
  superseded:
    - root: superseded/dcac_on_time_terminal
      reason: >-
        DC/AC's superseded target against the current one. The superseded target used the
        behaviour policy's fall, and the rewards flushed with it, even where the resampled
        actions could have changed the terminal step, and stored a training segment's cut as
        an ordinary step, so that a replayed sub-trajectory could join two episodes; the
        current target stops before such a terminal step and stores the cut as a truncation.
        HalfCheetah-v5 has no terminal steps, so only the second difference reaches its DC/AC
        cell, through the sub-trajectories that begin within Δmax - 1 steps of a segment's
        end (about 4 in 5000 starts): that cell's runs are the superseded target's.
      kept: [{agent: dcac, env: HalfCheetah-v5}]   # cells of the tables whose runs are its
