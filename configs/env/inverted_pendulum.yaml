defaults:
  - schema    # EnvConfig (torchrl_delay/training/config.py)
  - _self_
name: inverted_pendulum
id: InvertedPendulum-v5
max_episode_steps: 1000
