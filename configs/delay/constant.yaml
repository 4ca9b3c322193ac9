defaults:
  - schema_constant    # ConstantDelayConfig (torchrl_delay/training/config.py)
  - _self_
name: constant${.value}
kind: constant
value: 5
