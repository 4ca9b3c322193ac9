# BPQL on the conservative agent under the random delays (the paper's method).
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: conservative_bpql
view: conservative        # none | normal | latest | freeze | conservative | constant
loss: bpql        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
