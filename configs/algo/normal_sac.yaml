# SAC on the normal agent's currently usable state (Definition 1), no-op when none.
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: normal_sac
view: normal        # none | normal | latest | freeze | conservative | constant
loss: sac        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: observation
critic_key: observation
