"""Action delay: the actuator applies the most recent action that has arrived.

The action a_t sent at step t draws a delay e_t from a delay process and reaches the actuator
at step t + e_t. At each step the environment applies a_k with the largest k among the actions
that have arrived by then (an older action arriving late never overrides a newer one); before
any has arrived it applies ``initial_action`` (a no-op by default).

The policy sees the actions it sent and which may still be in flight, under
``"pending_actions"``: a_{t-D}, ..., a_{t-1} (D the process's maximum delay, oldest first,
no-ops before the episode started). Under a constant delay D the pair (s_t, pending actions) is
exactly the augmented state x_{t+D} of the observation-delay MDP with delay D: that is the
equivalence of observation and action delay the paper cites (tested in
``tests/test_action_delay.py``). The action the environment applied at step t is written to
``"applied_action"`` of the next tensordict.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_delay.delays import DelayProcess
from torchrl_delay.transforms.rules import LatestRule

__all__ = ["DelayedAction"]

_NEVER = torch.iinfo(torch.long).max // 4


class DelayedAction(Transform):
    """Random (or constant) action delays with a most-recent-arrival actuator.

    Args:
        delay: the action delay process.
        initial_action: applied until the first action arrives; defaults to zeros clipped
            into the action bounds.
        pending_key: where the last D sent actions go.
        applied_key: where the action the environment applied goes (next tensordict).
        seed: seeds the transform's generator (see ``DelayedObservation``).
    """

    invertible = True

    def __init__(
        self,
        delay: DelayProcess,
        *,
        initial_action: float | torch.Tensor | None = None,
        pending_key: NestedKey = "pending_actions",
        applied_key: NestedKey = "applied_action",
        seed: int | None = None,
    ):
        if not isinstance(delay, DelayProcess):
            raise ValueError(
                f"delay must be a torchrl_delay.delays.DelayProcess; got {type(delay).__name__}"
            )
        super().__init__()
        self.delay = delay
        self.window = delay.max_delay + 1
        self.pending_length = delay.max_delay
        self.initial_action = initial_action
        self.pending_key = pending_key
        self.applied_key = applied_key
        self._seed = seed
        self._generator: torch.Generator | None = None
        self._ready = False
        self._arrival_rule = LatestRule()

    def set_seed(self, seed: int) -> None:
        """Reseeds the delays (takes effect immediately)."""
        self._seed = int(seed)
        if self._generator is not None:
            self._generator.manual_seed(self._seed)

    def _action_spec(self):
        return self.parent.full_action_spec[self.parent.action_key]

    def transform_observation_spec(self, observation_spec):
        batch = observation_spec.shape
        action_spec = self._action_spec()
        action_shape = action_spec.shape[len(batch) :]
        shape = (*batch, self.pending_length, *action_shape)
        if isinstance(action_spec, Bounded):
            low = action_spec.space.low.unsqueeze(-len(action_shape) - 1).expand(shape).clone()
            high = action_spec.space.high.unsqueeze(-len(action_shape) - 1).expand(shape).clone()
            observation_spec[self.pending_key] = Bounded(
                low, high, shape=shape, dtype=action_spec.dtype, device=action_spec.device
            )
        else:
            observation_spec[self.pending_key] = Unbounded(
                shape=shape, dtype=action_spec.dtype, device=action_spec.device
            )
        observation_spec[self.applied_key] = action_spec.clone()
        return observation_spec

    def _allocate(self, data: TensorDictBase) -> None:
        batch_shape = data.batch_size
        action_spec = self._action_spec()
        device = action_spec.device
        n_envs = batch_shape.numel()
        action_shape = action_spec.shape[len(batch_shape) :]
        self._batch_shape, self._action_shape = batch_shape, action_shape
        self._action_key = self.parent.action_key
        self._rows = torch.arange(n_envs, device=device)
        self._ring = torch.zeros(
            n_envs, self.window, *action_shape, dtype=action_spec.dtype, device=device
        )
        self._arrival = torch.full((n_envs, self.window), _NEVER, dtype=torch.long, device=device)
        self._step_index = torch.zeros(n_envs, dtype=torch.long, device=device)
        self._applied_index = torch.full((n_envs,), -1, dtype=torch.long, device=device)
        if self.initial_action is None:
            initial = torch.zeros(action_shape, dtype=action_spec.dtype, device=device)
            if isinstance(action_spec, Bounded):
                low = action_spec.space.low.reshape(-1, *action_shape)[0]
                high = action_spec.space.high.reshape(-1, *action_shape)[0]
                initial = torch.maximum(torch.minimum(initial, high), low)
        else:
            initial = torch.as_tensor(self.initial_action, dtype=action_spec.dtype, device=device)
            initial = initial.expand(action_shape).clone()
        self._initial = initial
        self._applied = initial.expand(n_envs, *action_shape).clone()
        self._pending = initial.expand(n_envs, self.pending_length, *action_shape).clone()
        self._process_state = self.delay.initial_state(n_envs, device)
        if self._generator is None:
            seed = self._seed
            if seed is None:
                seed = int(torch.randint(0, 2**62, (), dtype=torch.long))
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(seed)
        self._last_applied: torch.Tensor | None = None
        self._ready = True

    def _emit_pending(self, data: TensorDictBase) -> TensorDictBase:
        data.set(
            self.pending_key, self._pending.reshape(*self._batch_shape, *self._pending.shape[1:])
        )
        return data

    def _reset(self, tensordict, tensordict_reset):
        if not self._ready or tensordict_reset.batch_size != self._batch_shape:
            self._allocate(tensordict_reset)
            reset = torch.ones_like(self._step_index, dtype=torch.bool)
        else:
            reset = tensordict.get("_reset", None) if tensordict is not None else None
            if reset is None:
                reset = torch.ones_like(self._step_index, dtype=torch.bool)
            else:
                reset = reset.reshape(self._rows.numel(), -1).any(-1)
        expand = reset.reshape(-1, *([1] * len(self._action_shape)))
        self._step_index = torch.where(reset, 0, self._step_index)
        self._applied_index = torch.where(reset, -1, self._applied_index)
        self._arrival[reset] = _NEVER
        self._applied = torch.where(expand, self._initial, self._applied)
        self._pending = torch.where(expand[:, None], self._initial, self._pending)
        self._process_state = self.delay.reset_state(self._process_state, reset)
        return self._emit_pending(tensordict_reset)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._ready:
            raise RuntimeError("DelayedAction: reset the environment before stepping it")
        action = tensordict.get(self._action_key)
        sent = action.reshape(self._rows.numel(), *self._action_shape)
        step, rows = self._step_index, self._rows
        delays, self._process_state = self.delay.sample(
            rows.numel(), self._generator, self._process_state
        )
        slot = step % self.window
        self._ring[rows, slot] = sent
        self._arrival[rows, slot] = step + delays
        previous = self._applied_index
        decision = self._arrival_rule.step(step, previous, self._arrival, rows)
        newer = (decision.used > previous).reshape(-1, *([1] * len(self._action_shape)))
        applied = torch.where(newer, self._ring[rows, decision.used % self.window], self._applied)
        self._applied_index, self._applied = decision.used, applied
        if self.pending_length:
            self._pending = torch.cat([self._pending[:, 1:], sent[:, None]], dim=1)
        tensordict.set(self._action_key, applied.reshape(action.shape))
        return tensordict

    def _step(self, tensordict, next_tensordict):
        self._step_index = self._step_index + 1
        next_tensordict.set(
            self.applied_key, self._applied.reshape(*self._batch_shape, *self._action_shape)
        )
        return self._emit_pending(next_tensordict)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(delay={self.delay!r})"
