name: walker2d
id: Walker2d-v5
max_episode_steps: 1000
