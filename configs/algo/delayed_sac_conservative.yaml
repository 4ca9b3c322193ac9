# Delayed-SAC on the conservative agent's view: always Δmax model steps from s_{t-Δmax}.
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: delayed_sac_conservative
view: conservative        # none | normal | latest | freeze | conservative | constant
loss: delayed_sac        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
