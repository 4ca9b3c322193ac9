# BPQL under the constant delay Δ = Δmax of the delay config (the paper's baseline).
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: bpql
view: constant        # none | normal | latest | freeze | conservative | constant
learner: bpql   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
