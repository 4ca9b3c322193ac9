defaults:
  - schema_none    # NoDelayConfig (torchrl_delay/training/config.py)
  - _self_
name: none
kind: none
