# SAC with actor and critic on the conservative agent's augmented state (no BPQL).
defaults:
  - sac_schema    # SACConfig (torchrl_delay/learners/sac.py)
  - _self_
name: conservative_sac
view: conservative        # none | normal | latest | freeze | conservative | constant
learner: sac   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: augmented_state
