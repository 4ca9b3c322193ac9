name: half_cheetah
id: HalfCheetah-v5
max_episode_steps: 1000
