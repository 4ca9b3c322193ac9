# Not one of the paper's tasks: fixed 200-step episodes, handy for deterministic tests.
defaults:
  - schema    # EnvConfig (torchrl_delay/training/config.py)
  - _self_
name: pendulum
id: Pendulum-v1
max_episode_steps: 200
