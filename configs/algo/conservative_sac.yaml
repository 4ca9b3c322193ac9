# SAC with actor and critic on the conservative agent's augmented state (no BPQL).
defaults:
  - schema    # AlgoConfig (torchrl_delay/training/config.py)
  - _self_
name: conservative_sac
view: conservative        # none | normal | latest | freeze | conservative | constant
loss: sac        # sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: augmented_state
