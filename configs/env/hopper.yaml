name: hopper
id: Hopper-v5
max_episode_steps: 1000
