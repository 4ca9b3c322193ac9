# Uniform random actions, no learning.
name: random
view: none        # none | normal | latest | freeze | conservative | constant
loss: none        # sac | bpql | delayed_sac | none
actor_key: observation
critic_key: observation
