# Conservative-VDPO (the paper's Section 4.5, Table 3): VDPO on the conservative agent under
# the random delays, s_{t-Δmax} used at every t; the same pieces as vdpo.yaml.
defaults:
  - vdpo_schema    # VDPOConfig (torchrl_delay/learners/vdpo.py)
  - _self_
name: conservative_vdpo
view: conservative        # none | normal | latest | freeze | conservative | constant
learner: vdpo   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
belief_width: 256     # VDPO's code: embedding 256, 1 head, 3 layers, dropout 0.1
belief_heads: 1
belief_layers: 3
belief_dropout: 0.1
kl_every: 1000       # VDPO's code: 1000 KL steps every 1000 steps (1: one in every update)
