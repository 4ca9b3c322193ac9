# SAC with actor and critic on the conservative agent's augmented state (no BPQL).
name: conservative_sac
view: conservative        # none | normal | latest | freeze | conservative | constant
loss: sac        # sac | bpql | delayed_sac | none
actor_key: augmented_state
critic_key: augmented_state
