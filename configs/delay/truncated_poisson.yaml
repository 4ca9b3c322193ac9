# The paper's Section 4.2 process: Poisson(rate) truncated to {0, ..., max_delay}.
defaults:
  - schema_truncated_poisson    # TruncatedPoissonDelayConfig (torchrl_delay/training/config.py)
  - _self_
name: poisson${.rate}-max${.max_delay}
kind: truncated_poisson
rate: 3.0
max_delay: 10
