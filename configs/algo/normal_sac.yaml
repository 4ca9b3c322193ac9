# SAC on the normal agent's currently usable state (Definition 1), no-op when none.
defaults:
  - sac_schema    # SACConfig (torchrl_delay/learners/sac.py)
  - _self_
name: normal_sac
view: normal        # none | normal | latest | freeze | conservative | constant
learner: sac   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: observation
critic_key: observation
