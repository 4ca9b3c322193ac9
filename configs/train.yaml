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
seeds: null                 # [0,1,2,...]: those seeds in one process, each its own run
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
# The SAC family's learner choices, for every agent alike. BPQL's code's, not Table 4's nor
# TorchRL's: they measured faster (issue 15's ablation, BENCHMARKS.md). The paper's Table 4
# with TorchRL's conventions: init=default alpha_init=0.2 temperature_loss=log_alpha
# update_order=joint.
alpha_init: 1.0             # Table 4: 0.2; BPQL's code: 1 (log α = 0)
temperature_loss: alpha     # alpha: BPQL code's -α (log π + H̄) | log_alpha: TorchRL's -log α (...)
init: orthogonal            # orthogonal: BPQL code's, zero biases | default: PyTorch's
update_order: sequential    # sequential: critic step, then actor and α | joint: one summed step
hidden: [256, 256]
eval_every: 5000
eval_episodes: 5
checkpoint_every: 5000
threads: 1
device: cpu                 # cpu | cuda | auto: policy, replay, losses (the simulator: CPU)
check_arrivals: false       # true: the conservative agent simulates and checks every arrival
                            # even where no state can be late (Proposition 3.1 measured)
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
