name: inverted_pendulum
id: InvertedPendulum-v5
max_episode_steps: 1000
