# TD3 with BPQL's beta critic on the conservative agent, an agent defined outside the
# library: `plugin` names the file that registers it (a path relative to this file). Its keys are typed and checked by TD3BPQLConfig once that file is imported.
name: conservative_td3_bpql
view: conservative
learner: td3_bpql
plugin: ../../td3_bpql.py   # relative to this file
actor_key: augmented_state
critic_key: true_observation
exploration_noise: 0.1   # TD3's: σ 0.1, 0.2 and c 0.5 of the half action range, delay 2
policy_noise: 0.2
noise_clip: 0.5
policy_delay: 2
