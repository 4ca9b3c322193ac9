# BPQL on the conservative agent under the random delays (the paper's method).
name: conservative_bpql
view: conservative        # none | normal | latest | freeze | conservative | constant
loss: bpql        # sac | bpql | delayed_sac | none
actor_key: augmented_state
critic_key: true_observation
