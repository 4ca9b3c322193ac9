# The paper's Tables 1, 2 and 3 (1M steps, 5 seeds, its -v3/-v2 tasks), quoted beside ours
# for reference: env -> Δmax -> agent -> [final return, delay-free normalized score or null].
# The random-policy and delay-free SAC rows do not depend on Δmax: they are under
# `references`, env -> agent -> [final return, null], and quoted in every Δmax's table.
# Our agents whose figure is another name's (the paper does not say which view its
# delayed-SAC used, so its figure is quoted against both) are under `quoted_as`.
quoted_as: {delayed_sac_normal: delayed_sac, delayed_sac_conservative: delayed_sac,
            dcac_rlrd: dcac}
references:
  HalfCheetah-v5: {random: [-285.01, null], sac: [8608.4, null]}
  InvertedPendulum-v5: {random: [5.6, null], sac: [964.3, null]}
  Hopper-v5: {random: [18.6, null], sac: [2435.2, null]}
  Walker2d-v5: {random: [1.9, null], sac: [3305.5, null]}
figures:
  HalfCheetah-v5:
    5: {normal_sac: [-279.5, null], conservative_bpql: [5583.9, 0.68], bpql: [5212.7, 0.62],
        delayed_sac: [4569.4, null], state_augmentation_mlp: [2442.1, null],
        dcac: [2561.8, null], conservative_vdpo: [4871.9, null]}
  InvertedPendulum-v5:
    5: {normal_sac: [32.2, null], conservative_bpql: [958.8, 0.99], bpql: [955.9, 1.00],
        delayed_sac: [964.2, null], state_augmentation_mlp: [283.1, null],
        dcac: [854.7, null], conservative_vdpo: [774.2, null]}
    10: {normal_sac: [31.3, null], conservative_bpql: [936.9, 0.98], bpql: [934.7, 0.97],
         delayed_sac: [947.6, null], state_augmentation_mlp: [58.7, null], dcac: [4.9, null],
         conservative_vdpo: [610.9, null]}
    20: {normal_sac: [24.3, null], conservative_bpql: [566.9, 0.58], bpql: [608.7, 0.58],
         delayed_sac: [933.5, null], state_augmentation_mlp: [24.3, null], dcac: [4.1, null],
         conservative_vdpo: [19.4, null]}
  Hopper-v5:
    5: {normal_sac: [89.2, null], dcac: [1931.6, null],
        delayed_sac: [2200.4, null], state_augmentation_mlp: [1946.1, null],
        conservative_bpql: [2174.1, 0.89], bpql: [2136.3, 0.88]}
    10: {normal_sac: [28.1, null], dcac: [1262.4, null], delayed_sac: [1878.5, null],
         state_augmentation_mlp: [1286.7, null], conservative_bpql: [2300.9, 0.94],
         bpql: [2129.2, 0.88]}
  Walker2d-v5:
    5: {normal_sac: [44.7, null], dcac: [2079.3, null],
        delayed_sac: [1910.1, null], state_augmentation_mlp: [2144.8, null],
        conservative_bpql: [2843.2, 0.85], bpql: [2577.4, 0.74]}
    10: {normal_sac: [40.9, null], dcac: [1492.5, null], delayed_sac: [1264.6, null],
         state_augmentation_mlp: [1148.3, null], conservative_bpql: [2122.3, 0.64],
         bpql: [2331.6, 0.70]}
# How the report names each agent.
labels:
  random: random policy
  sac: delay-free SAC
  normal_sac: normal SAC
  conservative_sac: conservative-SAC
  conservative_bpql: conservative-BPQL (random)
  conservative_td3_bpql: TD3-BPQL (examples/td3_bpql, random)
  bpql: BPQL (constant Δmax)
  bpql_authors: BPQL, the authors' code (constant 5)
  freeze_bpql: freeze (BPQL learner)
  delayed_sac_normal: delayed-SAC (normal view)
  delayed_sac_conservative: delayed-SAC (conservative view)
  state_augmentation_mlp: state augmentation-MLP
  normal_bpql: normal-BPQL
  dcac: DC/AC
  dcac_rlrd: DC/AC (its code's target)
  conservative_vdpo: conservative-VDPO (random)
  vdpo: VDPO (constant Δmax)
  conservative_bpql_q0.9: conservative-BPQL, 0.9 quantile
  conservative_bpql_q0.95: conservative-BPQL, 0.95 quantile
  conservative_bpql_q0.99: conservative-BPQL, 0.99 quantile
