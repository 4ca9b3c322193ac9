# VDPO, Variational Delayed Policy Optimization (Wu et al., NeurIPS 2024), under the constant
# delay Δ = Δmax of the delay config (as its paper): a reference SAC on the true state
# (learner-side data, the causal replay) and a delayed policy, a causal transformer over
# x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}) that reconstructs s_{t-Δ+1..t} and is cloned from
# the reference by KL (torchrl_delay/objectives/vdpo.py). It acts with the delayed policy only.
defaults:
  - vdpo_schema    # VDPOConfig (torchrl_delay/learners/vdpo.py)
  - _self_
name: vdpo
view: constant        # none | normal | latest | freeze | conservative | constant
learner: vdpo   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state
critic_key: true_observation
belief_width: 256     # VDPO's code: embedding 256, 1 head, 3 layers, dropout 0.1
belief_heads: 1
belief_layers: 3
belief_dropout: 0.1
kl_every: 1000       # VDPO's code: 1000 KL steps every 1000 steps (1: one in every update)
