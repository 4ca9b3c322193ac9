# Uniform random delays on {low, ..., high}; Δmax = high (the paper's Table 1 setting).
defaults:
  - schema_uniform    # UniformDelayConfig (torchrl_delay/training/config.py)
  - _self_
name: uniform${.low}-${.high}
kind: uniform
low: 0
high: 5
