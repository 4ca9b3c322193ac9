# Not one of the paper's tasks: fixed 200-step episodes, handy for deterministic tests.
name: pendulum
id: Pendulum-v1
max_episode_steps: 200
