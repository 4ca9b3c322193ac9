# Delayed-SAC on the conservative agent's view: always Δmax model steps from s_{t-Δmax}.
defaults:
  - delayed_sac_schema    # DelayedSACConfig (torchrl_delay/learners/delayed_sac.py)
  - _self_
name: delayed_sac_conservative
view: conservative        # none | normal | latest | freeze | conservative | constant
learner: delayed_sac   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
