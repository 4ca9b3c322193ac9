"""torchrl_delay: random observation and action delays, and the conservative agent, for TorchRL."""

from torchrl_delay.agents import (
    conservative_agent,
    constant_delay_agent,
    latest_agent,
    normal_agent,
)
from torchrl_delay.delays import (
    ConstantDelay,
    CorrelatedDelay,
    DelayProcess,
    EmpiricalDelay,
    LogNormalDelay,
    TraceDelay,
    TruncatedPoissonDelay,
    UniformDelay,
)
from torchrl_delay.models import FastTanhActor, make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss
from torchrl_delay.policy_keys import check_policy_keys, privileged_keys, true_state_keys
from torchrl_delay.replay import CausalWriter
from torchrl_delay.transforms import (
    ConservativeRule,
    DelayedAction,
    DelayedObservation,
    LateStateError,
    LatestRule,
    NormalRule,
)

#: the names TorchRL's sim-to-real transforms RFC gives these transforms
#: (https://github.com/pytorch/rl/issues/4422)
ObservationDelay = DelayedObservation
ActionDelay = DelayedAction

__version__ = "0.1.0"

__all__ = [
    "ActionDelay",
    "BPQLLoss",
    "CausalWriter",
    "ConservativeRule",
    "ConstantDelay",
    "CorrelatedDelay",
    "DelayProcess",
    "DelayedAction",
    "DelayedObservation",
    "EmpiricalDelay",
    "FastTanhActor",
    "LateStateError",
    "LatestRule",
    "LogNormalDelay",
    "NormalRule",
    "ObservationDelay",
    "TraceDelay",
    "TruncatedPoissonDelay",
    "UniformDelay",
    "check_policy_keys",
    "conservative_agent",
    "constant_delay_agent",
    "latest_agent",
    "make_actor",
    "make_qvalue",
    "normal_agent",
    "privileged_keys",
    "true_state_keys",
]
