name: humanoid
id: Humanoid-v5
max_episode_steps: 1000
