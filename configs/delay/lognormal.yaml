# Quantised log-normal delays (long-tailed), capped at `cap` (Appendix A.2).
defaults:
  - schema_lognormal    # LogNormalDelayConfig (torchrl_delay/training/config.py)
  - _self_
name: lognormal${.mu}-${.sigma}-cap${.cap}
kind: lognormal
mu: 1.0
sigma: 0.75
cap: 30
