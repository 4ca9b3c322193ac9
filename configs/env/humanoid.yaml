defaults:
  - schema    # EnvConfig (torchrl_delay/training/config.py)
  - _self_
name: humanoid
id: Humanoid-v5
max_episode_steps: 1000
