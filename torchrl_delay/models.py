"""The actor and critic networks of the paper's Table 4 (MLPs, ReLU), as TorchRL modules.

``make_actor`` builds π(a | input) as a ``ProbabilisticActor`` with a ``TanhNormal``
rescaled to the action bounds, the log standard deviation clamped to [-20, 2] as SAC's
and BPQL's reference code do. ``make_qvalue`` builds Q(state, a) as a ``ValueOperator``
over the concatenated state keys and the action. Which keys they read is what makes an
agent: SAC reads ``observation``, BPQL's actor ``augmented_state`` and its critic
``true_observation``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_delay.fast_modules import ConcatInputs, TanhGaussian

__all__ = ["FastTanhActor", "LocScale", "make_actor", "make_qvalue", "make_value"]

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class LocScale(nn.Module):
    """Splits the last dimension into (loc, scale), scale = exp(clamp(log_std, -20, 2))."""

    def forward(self, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, log_std = params.chunk(2, -1)
        return loc, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()


def _mlp(in_features: int, out_features: int, hidden: Sequence[int]) -> MLP:
    if not hidden or any(int(width) <= 0 for width in hidden):
        raise ValueError(f"hidden: positive layer widths expected, got {list(hidden)!r}")
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=[int(width) for width in hidden],
        activation_class=nn.ReLU,
    )


def make_actor(
    in_key: NestedKey,
    in_features: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (256, 256),
    action_key: NestedKey = "action",
) -> ProbabilisticActor:
    """π(a | ``in_key``): a tanh-squashed Gaussian within ``action_spec``'s bounds.

    Examples:
        An actor on the augmented state x_t of a Δ = 3 agent (1 state feature, 3 actions):

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_delay import make_actor
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> spec = StepIndexEnv().action_spec  # one action in [-1, 1]
        >>> actor = make_actor("augmented_state", 1 + 3, spec, hidden=(32, 32))
        >>> out = actor(TensorDict({"augmented_state": torch.randn(5, 4)}, batch_size=[5]))
        >>> out["action"].shape, bool((out["action"].abs() <= 1).all())
        (torch.Size([5, 1]), True)
    """
    action_dim = action_spec.shape[-1]
    net = TensorDictModule(
        nn.Sequential(_mlp(in_features, 2 * action_dim, hidden), LocScale()),
        in_keys=[in_key],
        out_keys=["loc", "scale"],
    )
    return ProbabilisticActor(
        net,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )


def make_qvalue(
    state_keys: Sequence[NestedKey],
    in_features: int,
    hidden: Sequence[int] = (256, 256),
    action_key: NestedKey = "action",
) -> ValueOperator:
    """Q(state, a) over the concatenation of ``state_keys`` and the action.

    ``in_features`` counts the state features and the action's together.

    Examples:
        BPQL's beta critic Q(s_t, a_t), on the true state (1 feature) and the action (1):

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_delay import make_qvalue
        >>> qvalue = make_qvalue(["true_observation"], 1 + 1, hidden=(32, 32))
        >>> data = TensorDict({"true_observation": torch.randn(5, 1),
        ...                    "action": torch.rand(5, 1)}, batch_size=[5])
        >>> qvalue(data)["state_action_value"].shape
        torch.Size([5, 1])
    """
    return ValueOperator(
        ConcatInputs(_mlp(in_features, 1, hidden)),
        in_keys=[*state_keys, action_key],
        out_keys=["state_action_value"],
    )


def make_value(state_key: NestedKey, in_features: int,
               hidden: Sequence[int] = (256, 256)) -> ValueOperator:
    """V(x) over ``state_key`` (DC/AC's state-value critic), writing ``state_value``."""
    return ValueOperator(ConcatInputs(_mlp(in_features, 1, hidden)), in_keys=[state_key],
                         out_keys=["state_value"])


def samples(default: ExplorationType = ExplorationType.DETERMINISTIC) -> bool:
    """Whether a policy draws a random action now: under ``ExplorationType.RANDOM``, or
    outside any exploration context when its default is RANDOM (TorchRL's probabilistic
    modules default to DETERMINISTIC: the mode)."""
    mode = exploration_type()
    return (default if mode is None else mode) == ExplorationType.RANDOM


class FastTanhActor(TensorDictModuleBase):
    """The policy of a [`make_actor`][torchrl_delay.models.make_actor] actor, acting without a
    distribution object.

    Same parameters (shared, not copied), same actions as the ``ProbabilisticActor``: a
    reparameterised tanh-Gaussian sample under ``ExplorationType.RANDOM`` (the collector's
    mode), the squashed location under ``DETERMINISTIC`` and, as TorchRL's actor, outside
    any exploration context (its ``default_interaction_type``). Building TorchRL's
    ``TanhNormal`` for every environment step cost about as much as the step itself.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_delay import FastTanhActor, make_actor
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = StepIndexEnv()
        >>> actor = make_actor("observation", 1, env.action_spec, hidden=(16,))
        >>> fast = FastTanhActor(actor)  # the same parameters
        >>> data = env.reset()
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     torch.allclose(fast(data.clone())["action"], actor(data.clone())["action"])
        True
    """

    def __init__(self, actor: ProbabilisticActor) -> None:
        super().__init__()
        in_key = actor.module[0].in_keys[0]
        self._head = TanhGaussian.from_actor(actor, in_key)
        if self._head is None:
            raise ValueError("actor: FastTanhActor takes the actors make_actor builds")
        self.actor = actor
        self.in_keys = [in_key]
        self.out_keys = [actor.out_keys[-1]]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        inputs = tensordict.get(self.in_keys[0])
        if samples(self.actor.default_interaction_type):
            action, _ = self._head.sample(inputs)
        else:  # mode, median, mean, deterministic
            action = self._head.mode(inputs)
        tensordict.set(self.out_keys[0], action)
        return tensordict
