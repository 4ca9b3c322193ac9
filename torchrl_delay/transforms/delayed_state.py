"""DC/AC's augmented observation as one vector: the latest state, every buffered action and
the state's age, one-hot.

x_t = (s_u, a_{t-H}, ..., a_{t-1}, onehot(t - u)) with H = Δmax, the whole action buffer
(unmasked, as DC/AC's model reads it) and the age in {0, ..., H}.
[`StateLayout`][torchrl_delay.transforms.delayed_state.StateLayout] says where each part sits, so
that a loss can put resampled actions into the buffer of a stored x_t without rebuilding it
(`StateLayout.with_last_actions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["DelayedStateVector", "StateLayout"]


@dataclass(frozen=True)
class StateLayout:
    """Where the parts of x_t sit in its vector: [state | H actions, oldest first | age].

    Examples:
        >>> import torch
        >>> from torchrl_delay.transforms import StateLayout
        >>> layout = StateLayout(state_size=1, history_length=3, action_size=1)
        >>> layout.size, layout.history_start, layout.history_end  # [s | a a a | 4 ages]
        (8, 1, 4)
        >>> x = torch.arange(8.0)
        >>> layout.with_last_actions(x, torch.full((3, 1), 9.0), count=1).tolist()
        [0.0, 1.0, 2.0, 9.0, 4.0, 5.0, 6.0, 7.0]
    """

    state_size: int
    history_length: int
    action_size: int

    @property
    def history_start(self) -> int:
        return self.state_size

    @property
    def history_end(self) -> int:
        return self.state_size + self.history_length * self.action_size

    @property
    def size(self) -> int:
        return self.history_end + self.history_length + 1

    def with_last_actions(self, x: torch.Tensor, actions: torch.Tensor,
                          count: torch.Tensor | int) -> torch.Tensor:
        """x with the last ``count`` actions of its buffer replaced by ``actions[..., :count,
        :]`` (the buffer's newest entries, in order). ``count`` may differ per row (a tensor
        of x's batch shape); ``actions`` is (*batch, H, A)."""
        history, length = x[..., self.history_start:self.history_end], self.history_length
        history = history.unflatten(-1, (length, self.action_size))
        if isinstance(count, int):
            if count == 0:
                return x
            history = torch.cat([history[..., : length - count, :],
                                 actions[..., :count, :]], dim=-2)
        else:
            # entry j of the buffer takes new action j - (H - count) where that is >= 0
            slot = torch.arange(length, device=x.device) - (length - count).unsqueeze(-1)
            new = actions.gather(-2, slot.clamp(min=0).unsqueeze(-1).expand_as(history))
            history = torch.where((slot >= 0).unsqueeze(-1), new, history)
        return torch.cat([x[..., : self.history_start], history.flatten(-2),
                          x[..., self.history_end:]], dim=-1)


class DelayedStateVector(Transform):
    """Writes ``out_key`` = [``state_key``, flattened ``history_key``, onehot(``age_key``)].

    Place it after a [`DelayedObservation`][torchrl_delay.DelayedObservation] with a variable-length
    rule (``"latest"``: the state, the last H = Δmax actions and the age t - u <= H).

    Examples:
        >>> from torchrl.envs import Compose, TransformedEnv
        >>> from torchrl_delay import UniformDelay, latest_agent
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> from torchrl_delay.transforms import DelayedStateVector
        >>> vector = DelayedStateVector()
        >>> delayed = latest_agent(UniformDelay(1, 3), seed=0)
        >>> env = TransformedEnv(StepIndexEnv(), Compose(delayed, vector))
        >>> env.observation_spec["delayed_state"].shape  # 1 state, 3 actions, 4 ages one-hot
        torch.Size([8])
        >>> vector.layout  # set with the specs
        StateLayout(state_size=1, history_length=3, action_size=1)
        >>> x = env.rollout(5)["delayed_state"]
        >>> x.shape, bool((x[:, -4:].sum(-1) == 1).all())
        (torch.Size([5, 8]), True)
    """

    def __init__(self, state_key: NestedKey = "observation",
                 history_key: NestedKey = "action_history", age_key: NestedKey = "state_age",
                 out_key: NestedKey = "delayed_state") -> None:
        super().__init__(in_keys=[state_key, history_key, age_key], out_keys=[out_key])
        self.state_key, self.history_key, self.age_key = state_key, history_key, age_key
        self.out_key = out_key
        self.layout: StateLayout | None = None

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        state, history = observation_spec[self.state_key], observation_spec[self.history_key]
        batch = len(observation_spec.shape)
        if self.age_key not in observation_spec.keys(True, True):
            raise KeyError(f"age_key: {self.age_key!r} is not an observation; use a "
                           "variable-length rule (DelayedObservation(..., 'latest'))")
        length, action_size = history.shape[batch], history.shape[batch + 1:].numel()
        self.layout = StateLayout(state.shape[batch:].numel(), length, action_size)
        observation_spec[self.out_key] = Unbounded(
            shape=(*observation_spec.shape, self.layout.size), dtype=state.dtype,
            device=state.device)
        return observation_spec

    def _vector(self, tensordict: TensorDictBase) -> TensorDictBase:
        missing = [key for key in (self.state_key, self.history_key, self.age_key)
                   if key not in tensordict.keys(True)]
        if missing:
            raise KeyError(f"DelayedStateVector: {missing[0]!r} is not in the data; it reads "
                           "what a variable-length rule writes: put it after "
                           "DelayedObservation(..., 'latest')")
        state = tensordict.get(self.state_key)
        batch = state.shape[: state.ndim - 1]
        raw_history = tensordict.get(self.history_key)
        # the specs' layout; stepped before its specs were read, each batch's own
        layout = self.layout or StateLayout(state.shape[-1], raw_history.shape[len(batch)],
                                            raw_history.shape[len(batch) + 1:].numel())
        history = raw_history.reshape(*batch, -1).to(state.dtype)
        age = tensordict.get(self.age_key).reshape(batch)
        onehot = torch.nn.functional.one_hot(age.clamp(max=layout.history_length),
                                             layout.history_length + 1).to(state.dtype)
        tensordict.set(self.out_key, torch.cat([state, history, onehot], dim=-1))
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._vector(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        return self._vector(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._vector(tensordict)
