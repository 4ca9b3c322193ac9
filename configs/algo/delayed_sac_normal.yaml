# Delayed-SAC on the normal agent's view: the dynamics model rolls s_u forward over the
# t - u actions since, and a SAC actor of the original state acts on the prediction.
defaults:
  - delayed_sac_schema    # DelayedSACConfig (torchrl_delay/learners/delayed_sac.py)
  - _self_
name: delayed_sac_normal
view: normal        # none | normal | latest | freeze | conservative | constant
learner: delayed_sac   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
