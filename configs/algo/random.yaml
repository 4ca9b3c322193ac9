# Uniform random actions, no learning.
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: random
view: none        # none | normal | latest | freeze | conservative | constant
loss: none        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: observation
critic_key: observation
