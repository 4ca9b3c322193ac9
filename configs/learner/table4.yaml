# @package _global_
# The paper's Table 4 learner choices with TorchRL's conventions: PyTorch's default
# initialisation, α₀ = 0.2, the -log α (log π + H̄) temperature loss and one summed step.
# The train defaults follow BPQL's code instead (TrainConfig); the benchmark suites that
# trained on these choices pick this file (`- /learner: table4` in an experiment's
# defaults), so that their remaining jobs match their finished ones.
init: default
alpha_init: 0.2
temperature_loss: log_alpha
update_order: joint
