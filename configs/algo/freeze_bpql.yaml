# The freeze agent (Appendix A.1): the newest arrived state while the augmented state holds
# at most freeze_length actions; no-ops from then until a timely state (one at most the
# delay's minimum old) arrives. BPQL's learner: actor on x_t and its age, critic on s_t.
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: freeze_bpql
view: freeze        # none | normal | latest | freeze | conservative | constant
learner: bpql   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state_with_age
critic_key: true_observation
freeze_length: 3    # about E[Δ] of the paper's uniform {1..5}; >= Δmax never freezes
