# Uniform random actions, no learning.
name: random
view: none        # none | normal | conservative | constant
loss: none        # sac | bpql | none
actor_key: observation
critic_key: observation
