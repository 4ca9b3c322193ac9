defaults:
  - schema    # EnvConfig (torchrl_delay/training/config.py)
  - _self_
name: hopper
id: Hopper-v5
max_episode_steps: 1000
