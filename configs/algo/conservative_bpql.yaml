# BPQL on the conservative agent under the random delays (the paper's method).
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: conservative_bpql
view: conservative        # none | normal | latest | freeze | conservative | constant
learner: bpql   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
