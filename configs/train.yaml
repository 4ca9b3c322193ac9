# The train recipe: `python recipes/train.py [algo=...] [env=...] [delay=...] [key=value ...]`.
# The defaults below are the paper's (Table 4 and BPQL's code); `experiment: quick` on the
# last line of the defaults list is the README's main job, a small run that trains on a
# laptop CPU in minutes. `experiment=paper` restores the full protocol. (It comes after
# _self_, so its values win over this file's.)
defaults:
  - algo: conservative_bpql
  - env: inverted_pendulum
  - delay: uniform
  - _self_
  - experiment: quick

seed: 0
total_frames: 1000000
frames_per_batch: 50        # BPQL's update_every: 50 steps, then 50 updates
init_random_frames: 10000   # BPQL's start_step: uniform random actions before
update_after: 1000          # BPQL's update_after
utd_ratio: 1                # updates per collected frame
batch_size: 256
buffer_size: 1000000
gamma: 0.99
lr: 3.0e-4
tau: 0.005                  # soft update: target <- 0.995 target + 0.005 online
alpha_init: 0.2
temperature_loss: log_alpha # log_alpha: TorchRL's -log α (log π + H̄) | alpha: BPQL code's -α (...)
init: default               # default: PyTorch's | orthogonal: BPQL code's (zero biases)
update_order: joint         # joint: one step on the summed losses | sequential: critic first
hidden: [256, 256]
eval_every: 5000
eval_episodes: 5
checkpoint_every: 5000
threads: 1
device: cpu                 # cpu | cuda | auto: policy, replay, losses (the simulator: CPU)
logger: csv                 # csv | tensorboard | wandb | none
wandb_project: torchrl_delay
resume: true
progress: true
runs_root: runs
run_dir: ${runs_root}/${algo.name}/${env.name}/${delay.name}/seed${seed}

hydra:
  run:
    dir: ${run_dir}
  sweep:               # multirun: the same folders, so a re-run skips finished runs
    dir: ${runs_root}
    subdir: ${algo.name}/${env.name}/${delay.name}/seed${seed}
  job:
    chdir: false
