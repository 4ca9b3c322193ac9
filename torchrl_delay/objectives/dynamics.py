"""The dynamics model's regression loss (delayed-SAC's model,
[`torchrl_delay.model_based`][torchrl_delay.model_based]).

A TorchRL ``LossModule`` so that it follows the same conventions as the agent's loss: keys
re-mapped with [`set_keys`][torchrl_delay.objectives.bpql.BPQLLoss.set_keys], ``in_keys`` for the
replay writer, and a ``loss_*`` entry the train loop sums with the others.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

__all__ = ["DynamicsLoss"]


class DynamicsLoss(LossModule):
    """Squared error of f(s_t, a_t) against s_{t+1}, summed over features, batch mean.

    Args:
        model: f(state, action) -> next state (e.g.
            [`DynamicsModel`][torchrl_delay.model_based.DynamicsModel]).

    Returns, from ``forward``: ``loss_model`` (to minimise) and ``model_error`` (the root
    mean squared error per feature, detached, for logging).

    Train it on observed transitions only: the causal replay writer releases a transition
    once its next state has arrived, so the model never learns from what the agent has
    not seen.

    Examples:
        ``StepIndexEnv``'s dynamics are s_{t+1} = s_t + 1, so that model makes no error:

        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import constant_delay_agent
        >>> from torchrl_delay.objectives import DynamicsLoss
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> class PlusOne(torch.nn.Module):
        ...     def forward(self, state, action):
        ...         return state + 1
        >>> loss = DynamicsLoss(PlusOne())
        >>> loss.in_keys
        ['true_observation', 'action', ('next', 'true_observation')]
        >>> data = TransformedEnv(StepIndexEnv(), constant_delay_agent(2)).rollout(5)
        >>> {name: float(value) for name, value in loss(data).items()}
        {'loss_model': 0.0, 'model_error': 0.0}
    """

    @dataclass
    class _AcceptedKeys:
        """Attributes:
            state: s_t (and s_{t+1} under ``"next"``); defaults to ``"true_observation"``,
                which [`DelayedObservation`][torchrl_delay.DelayedObservation] writes.
            action: a_t; defaults to ``"action"``.
        """

        state: NestedKey = "true_observation"
        action: NestedKey = "action"

    default_keys = _AcceptedKeys

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model
        self._set_in_keys()

    def _set_in_keys(self) -> None:
        keys = self.tensor_keys
        self._in_keys = [keys.state, keys.action, ("next", keys.state)]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    @property
    def in_keys(self) -> list[NestedKey]:
        return self._in_keys

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        state = tensordict.get(keys.state)
        predicted = self.model(state, tensordict.get(keys.action))
        squared = (predicted - tensordict.get(("next", keys.state))).pow(2)
        return TensorDict(
            {"loss_model": squared.sum(-1).mean(),
             "model_error": squared.detach().mean().sqrt()},
            batch_size=[],
        )
