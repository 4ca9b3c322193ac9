# The normal agent (Definition 1: states in generation order, one new state a step) with
# BPQL's learner: actor on its variable-length x_t (padded to Δmax) and age, critic on s_t.
# Figure 3's normal agent: only the usage rule differs from conservative-BPQL.
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: normal_bpql
view: normal        # none | normal | latest | freeze | conservative | constant
learner: bpql   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state_with_age
critic_key: true_observation
