# @package _global_
# The learner-choice ablation: which of BPQL's code's choices make it learn sooner. BPQL under a
# constant observation delay of 5 on HalfCheetah-v5 (the paper's BPQL baseline; our
# conservative-BPQL under uniform {1..5} delays is the same computation), the paper's
# hyperparameters (train.yaml) but for the four choices each variant names:
#   init             default (PyTorch's) | orthogonal (BPQL's code: orthogonal, zero biases)
#   alpha_init       0.2 (the paper's Table 4) | 1.0 (BPQL's code: log α = 0)
#   temperature_loss log_alpha (TorchRL's) | alpha (BPQL's code: -α (log π + H̄))
#   update_order     joint (one step on the summed losses, TorchRL's convention) |
#                    sequential (BPQL's code: critic step, then actor and α on the new critic)
# 60k steps; the statistic is the mean evaluation at 20k..40k (the early return). A Hydra multirun alone:
#   python recipes/train.py -m experiment=bench_sample_efficiency hydra/launcher=local
# or as a resumable queue: python benchmarks/learning/sweep.py --suite sample_efficiency
defaults:
  - override /algo: bpql
  - override /env: half_cheetah
  - override /delay: constant

delay:
  value: 5
total_frames: 60000
progress: false
runs_root: benchmarks/runs/sample_efficiency
run_dir: ${runs_root}/${variant}/${algo.name}/${env.name}/${delay.name}/seed${seed}

variant: today
variants:
  today: {init: default, alpha_init: 0.2, temperature_loss: log_alpha, update_order: joint}
  orthogonal: {init: orthogonal, alpha_init: 0.2, temperature_loss: log_alpha,
               update_order: joint}
  temperature: {init: default, alpha_init: 1.0, temperature_loss: alpha, update_order: joint}
  orthogonal_temperature: {init: orthogonal, alpha_init: 1.0, temperature_loss: alpha,
                           update_order: joint}
  authors: {init: orthogonal, alpha_init: 1.0, temperature_loss: alpha,
            update_order: sequential}
init: ${variants.${variant}.init}
alpha_init: ${variants.${variant}.alpha_init}
temperature_loss: ${variants.${variant}.temperature_loss}
update_order: ${variants.${variant}.update_order}

hydra:
  sweeper:
    params:
      seed: 0,1,2
      # BPQL's code's full recipe first; Table 4's choices (the variant named `today`) last:
      # the committed Table 1 runs hold them already, at 100k steps
      variant: authors,orthogonal_temperature,temperature,orthogonal,today
