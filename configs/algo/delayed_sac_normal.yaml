# Delayed-SAC on the normal agent's view: the dynamics model rolls s_u forward over the
# t - u actions since, and a SAC actor of the original state acts on the prediction.
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: delayed_sac_normal
view: normal        # none | normal | latest | freeze | conservative | constant
loss: delayed_sac        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
