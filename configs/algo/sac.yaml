# Delay-free SAC: no delay at all (the delay config is ignored).
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: sac
view: none        # none | normal | latest | freeze | conservative | constant
loss: sac        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: observation
critic_key: observation
