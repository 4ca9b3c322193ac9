# Uniform random actions, no learning.
defaults:
  - none_schema    # NoLearnerConfig (torchrl_delay/learners/sac.py)
  - _self_
name: random
view: none        # none | normal | latest | freeze | conservative | constant
learner: none   # the registered learner: sac | bpql | delayed_sac | dcac | vdpo | none
actor_key: observation
critic_key: observation
