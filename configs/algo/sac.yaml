# Delay-free SAC: no delay at all (the delay config is ignored).
name: sac
view: none        # none | normal | conservative | constant
loss: sac        # sac | bpql | none
actor_key: observation
critic_key: observation
