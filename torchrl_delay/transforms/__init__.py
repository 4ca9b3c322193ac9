"""TorchRL transforms for delayed environments."""

from torchrl_delay.transforms._common import SeededTransform
from torchrl_delay.transforms.action_delay import DelayedAction
from torchrl_delay.transforms.arrived_reward import ArrivedReward
from torchrl_delay.transforms.delayed_state import DelayedStateVector, StateLayout
from torchrl_delay.transforms.observation_delay import WARMUP_ACTIONS, DelayedObservation
from torchrl_delay.transforms.rules import (
    ConservativeRule,
    LateStateError,
    LatestRule,
    NormalRule,
    UsageRule,
)

__all__ = [
    "WARMUP_ACTIONS",
    "ArrivedReward",
    "ConservativeRule",
    "DelayedAction",
    "DelayedObservation",
    "DelayedStateVector",
    "LateStateError",
    "LatestRule",
    "NormalRule",
    "SeededTransform",
    "StateLayout",
    "UsageRule",
]
