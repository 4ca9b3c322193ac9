# DC/AC, the Delay-Correcting Actor-Critic (Bouteiller et al., ICLR 2021): the latest arrived
# state with the whole action buffer and its age (one-hot) as x_t, a twin state-value critic
# V(x_t), and the value target of partial trajectory resampling over sub-trajectories of Δmax
# steps (torchrl_delay/objectives/dcac.py). It learns from the rewards that arrive with the
# states, not from r(s_t, a_t). Every delay must be at least 1 step (its paper's assumption).
# The authors' code (rlrd) differs from the train defaults in: a fixed α = 0.2
# (entropy_scale 1 / reward_scale 5: fixed_alpha=true alpha_init=0.2), one summed optimiser
# step (update_order=joint), and its target recursion (algo.dcac_target=rlrd); see README.
defaults:
  - dcac_schema    # DCACConfig (torchrl_delay/learners/dcac.py)
  - _self_
name: dcac
view: latest        # none | normal | latest | freeze | conservative | constant
learner: dcac   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: delayed_state
critic_key: delayed_state
dcac_target: paper   # paper: its paper's equations | rlrd: the authors' code's recursion
