# BPQL under the constant delay Δ = Δmax of the delay config (the paper's baseline).
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: bpql
view: constant        # none | normal | latest | freeze | conservative | constant
loss: bpql        # the agent's registered name: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
