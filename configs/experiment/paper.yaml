# @package _global_
# The paper's protocol: 1M steps with the defaults of train.yaml (Table 4).
total_frames: 1000000
