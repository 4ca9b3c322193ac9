name: ant
id: Ant-v5
max_episode_steps: 1000
