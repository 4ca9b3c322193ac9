# Conservative-BPQL with the quantile cut-off (Appendix A.2): Δ is the delay process's
# max_delay_quantile quantile (a pseudo-maximum); a state not arrived by then is late and
# the last used state is reused (counted in late_states).
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: conservative_bpql_q${.max_delay_quantile}
view: conservative        # none | normal | latest | freeze | conservative | constant
learner: bpql   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
max_delay_quantile: 0.95
