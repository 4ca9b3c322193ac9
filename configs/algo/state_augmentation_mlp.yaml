# State augmentation-MLP (Wang et al., "Addressing Signal Delay in Deep Reinforcement
# Learning", ICLR 2024): the actor reads the newest arrived state and the action history
# (padded to Δmax); the critic is their delay-reconciled one, Q(s_t, a_t) on the true state,
# used only in training (BPQL's beta critic has the same form). Our additions: the history
# entries before s_u are masked to zero and the age t - u is appended, so the actor knows
# which actions follow s_u; their auxiliary prediction losses are left out (the paper's
# "MLP" variant).
defaults:
  - bpql_schema    # BPQLConfig (torchrl_delay/learners/sac.py)
  - _self_
name: state_augmentation_mlp
view: latest        # none | normal | latest | freeze | conservative | constant
learner: bpql   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: augmented_state_with_age
critic_key: true_observation
