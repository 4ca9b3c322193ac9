# Delay-free SAC: no delay at all (the delay config is ignored).
defaults:
  - sac_schema    # SACConfig (torchrl_delay/learners/sac.py)
  - _self_
name: sac
view: none        # none | normal | latest | freeze | conservative | constant
learner: sac   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: observation
critic_key: observation
