# REDQ on the conservative agent, on TorchRL's own REDQLoss: an agent defined outside the
# library. `plugin` names the file that registers it (a path relative to this file). Its keys
# are typed and checked by REDQConfig once that file is imported.
name: conservative_redq
view: conservative
learner: redq
plugin: ../../redq.py
actor_key: augmented_state
critic_key: augmented_state   # REDQLoss gives its critics what its actor reads
num_qvalue_nets: 5   # REDQ's N (its paper: 10) and M
sub_sample_len: 2
