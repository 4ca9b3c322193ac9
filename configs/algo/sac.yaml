# Delay-free SAC: no delay at all (the delay config is ignored).
name: sac
view: none        # none | normal | latest | freeze | conservative | constant
loss: sac        # sac | bpql | delayed_sac | none
actor_key: observation
critic_key: observation
