defaults:
  - schema    # EnvConfig (torchrl_delay/training/config.py)
  - _self_
name: walker2d
id: Walker2d-v5
max_episode_steps: 1000
