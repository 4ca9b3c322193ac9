defaults:
  - schema    # EnvConfig (torchrl_delay/training/config.py)
  - _self_
name: half_cheetah
id: HalfCheetah-v5
max_episode_steps: 1000
