# @package _global_
# BPQL's code's learner choices: the train defaults (TrainConfig), written out.
init: orthogonal
alpha_init: 1.0
temperature_loss: alpha
update_order: sequential
