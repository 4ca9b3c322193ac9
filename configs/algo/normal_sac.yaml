# SAC on the normal agent's currently usable state (Definition 1), no-op when none.
name: normal_sac
view: normal        # none | normal | latest | freeze | conservative | constant
loss: sac        # sac | bpql | delayed_sac | none
actor_key: observation
critic_key: observation
