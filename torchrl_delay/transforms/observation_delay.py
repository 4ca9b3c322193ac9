"""The observation-delay transform: random arrivals, a usage rule and the augmented state.

Timing contract (``DESIGN.md``): reset generates s_0; at step t the agent sends a_t and the
environment generates s_{t+1}, r_t and the done flags of that transition. Every generated
state s_n draws a delay d_n and arrives at step n + d_n; its reward and done flags travel
with it. A usage rule (``rules.py``) picks the used index u_t among the arrived states, and
the policy sees

- ``in_key`` (e.g. ``"observation"``): s_{u_t}, the used state (zeros while nothing is usable);
- ``"action_history"``: the last H executed actions a_{t-H}, ..., a_{t-1} (H = Δ for the
  conservative rule, the process's maximum delay otherwise), oldest first;
- ``"action_history_mask"``: which of those belong to the augmented state (a_u, ..., a_{t-1});
- ``"state_age"``: t - u_t;
- ``"augmented_state"``: x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}) flattened into one vector
  (masked actions zeroed for the variable-length rules).

The true current state s_t stays under ``("true", in_key)`` for learners (BPQL's beta critic);
policies must not read it (:func:`torchrl_delay.check_policy_keys`). Rewards and done flags are
left on time under their usual keys: the episode ends when the environment ends, and learners
must respect causality through the replay writer. The reward and done that arrived with the
used state are under ``("delay", "reward")`` and ``("delay", "done")``.

While nothing is usable (the conservative warm-up t < Δ, or before s_0 arrives) the policy's
action is replaced by a no-op or a uniformly random action (``warmup_action``), and the
executed action is what enters the history.

State lives on the module (as ``CatFrames`` keeps its buffers), not in the tensordict: a
Δ = 20 queue copied into every stored frame would multiply the replay buffer's size by 21.
The queue is a ring indexed by generation step mod (window): O(1) writes and reads a step.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_delay.delays import DelayProcess, check_non_negative_int
from torchrl_delay.transforms.rules import UsageRule, make_rule

__all__ = ["WARMUP_ACTIONS", "DelayedObservation"]

WARMUP_ACTIONS = ("noop", "random")
_NEVER = torch.iinfo(torch.long).max // 4  # the arrival step of a slot with no state in it


def _as_key_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


class DelayedObservation(Transform):
    """Random observation delays and the agent that copes with them, as one transform.

    Args:
        delay: the delay process (``torchrl_delay.delays``).
        rule: ``"conservative"`` (default), ``"normal"``, ``"latest"`` or a
            :class:`~torchrl_delay.transforms.rules.UsageRule`.
        max_delay: the conservative agent's Δ. Defaults to ``delay.max_delay``. A smaller
            value is a pseudo-maximum (paper Appendix A.2) and needs ``late="reuse"``
            unless the process never exceeds it. Not used by the other rules.
        late: ``"raise"`` (default) or ``"reuse"`` when a due state has not arrived.
        in_keys: observation entries to delay. Defaults to ``["observation"]``.
        warmup_action: ``"noop"`` (default) or ``"random"``: the action executed while nothing
            is usable.
        noop_action: the no-op, broadcast to the action's shape; defaults to zeros clipped
            into the action bounds.
        true_group: where the true current states go, ``(true_group, in_key)``.
        info_group: where the bookkeeping entries go (``used_step``, ``used_delay``,
            ``warmup``, ``late_count``, ``reward``, ``done``).
        history_key, history_mask_key, age_key, augmented_key: output entry names.
        seed: seeds the transform's own generator (delays and random warm-up actions).
            Defaults to a draw from torch's global generator at the first reset.
            Give each worker of a ``ParallelEnv`` its own seed, or put the transform outside
            the batched environment.

    Attributes (running totals since construction, int64 tensors of shape (B,)):
        late_states: due states that had not arrived (conservative rule).
        skipped_states: states overtaken by a newer arrival and never used (latest rule).
        unused_at_episode_end: states generated after the last used one when an episode ended.
    """

    invertible = True

    def __init__(
        self,
        delay: DelayProcess,
        rule: str | UsageRule = "conservative",
        *,
        max_delay: int | None = None,
        late: str = "raise",
        in_keys: Sequence[NestedKey] | None = None,
        warmup_action: str = "noop",
        noop_action: float | torch.Tensor | None = None,
        true_group: str = "true",
        info_group: str = "delay",
        history_key: NestedKey = "action_history",
        history_mask_key: NestedKey = "action_history_mask",
        age_key: NestedKey = "state_age",
        augmented_key: NestedKey = "augmented_state",
        seed: int | None = None,
    ):
        if not isinstance(delay, DelayProcess):
            raise ValueError(
                f"delay must be a torchrl_delay.delays.DelayProcess; got {type(delay).__name__}"
            )
        if max_delay is None:
            max_delay = delay.max_delay
        max_delay = check_non_negative_int(max_delay, "max_delay")
        if warmup_action not in WARMUP_ACTIONS:
            raise ValueError(
                f"warmup_action must be one of {WARMUP_ACTIONS}; got {warmup_action!r}"
            )
        in_keys = ["observation"] if in_keys is None else list(in_keys)
        if not in_keys:
            raise ValueError("in_keys must name at least one observation entry")
        super().__init__(in_keys=in_keys, out_keys=list(in_keys))
        self.delay = delay
        self.rule = make_rule(rule, max_delay, late=late)
        self.max_delay = max_delay
        self.history_length = self.rule.history_length(delay.max_delay)
        self.window = self.rule.window(delay.max_delay)
        self.warmup_action = warmup_action
        self.noop_action = noop_action
        self.true_keys = [(true_group, *_as_key_tuple(k)) for k in self.in_keys]
        self.info_group = info_group
        self.history_key = history_key
        self.history_mask_key = history_mask_key
        self.age_key = age_key
        self.augmented_key = augmented_key
        self._seed = seed
        self._generator: torch.Generator | None = None
        self._queue_ready = False
        self._warmup: torch.Tensor | None = None

    # ----------------------------------------------------------------- keys and specs
    def _info(self, name: str) -> tuple[str, str]:
        return (self.info_group, name)

    @property
    def action_key(self) -> NestedKey:
        return self.parent.action_key

    def set_seed(self, seed: int) -> None:
        """Reseeds the delays and random warm-up actions (takes effect immediately)."""
        self._seed = int(seed)
        if self._generator is not None:
            self._generator.manual_seed(self._seed)

    def _action_spec(self):
        return self.parent.full_action_spec[self.action_key]

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = observation_spec.shape
        for in_key, true_key in zip(self.in_keys, self.true_keys, strict=True):
            if in_key not in observation_spec.keys(True, True):
                raise KeyError(
                    f"in_keys entry {in_key!r} is not an observation of the environment; "
                    f"available: {list(observation_spec.keys(True, True))}"
                )
            observation_spec[true_key] = observation_spec[in_key].clone()
        action_spec = self._action_spec()
        action_shape = action_spec.shape[len(batch) :]
        history_shape = (*batch, self.history_length, *action_shape)
        device = action_spec.device
        if isinstance(action_spec, Bounded):
            low = action_spec.space.low.unsqueeze(-len(action_shape) - 1).expand(history_shape)
            high = action_spec.space.high.unsqueeze(-len(action_shape) - 1).expand(history_shape)
            observation_spec[self.history_key] = Bounded(
                low.clone(),
                high.clone(),
                shape=history_shape,
                dtype=action_spec.dtype,
                device=device,
            )
        else:
            observation_spec[self.history_key] = Unbounded(
                shape=history_shape, dtype=action_spec.dtype, device=device
            )
        observation_spec[self.history_mask_key] = Binary(
            n=self.history_length,
            shape=(*batch, self.history_length),
            dtype=torch.bool,
            device=device,
        )
        observation_spec[self.age_key] = Unbounded(
            shape=(*batch, 1), dtype=torch.long, device=device
        )
        flat_size, flat_dtype = 0, action_spec.dtype
        for in_key in self.in_keys:
            spec = observation_spec[in_key]
            flat_size += spec.shape[len(batch) :].numel()
            flat_dtype = torch.promote_types(flat_dtype, spec.dtype)
        flat_size += self.history_length * action_shape.numel()
        observation_spec[self.augmented_key] = Unbounded(
            shape=(*batch, flat_size), dtype=flat_dtype, device=device
        )
        info = {
            "used_step": Unbounded(shape=(*batch, 1), dtype=torch.long, device=device),
            "used_delay": Unbounded(shape=(*batch, 1), dtype=torch.long, device=device),
            "late_count": Unbounded(shape=(*batch, 1), dtype=torch.long, device=device),
            "warmup": Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=device),
        }
        reward_spec = self.parent.full_reward_spec[self.parent.reward_key]
        info["reward"] = Unbounded(shape=reward_spec.shape, dtype=reward_spec.dtype, device=device)
        info["done"] = Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=device)
        for name, spec in info.items():
            observation_spec[self._info(name)] = spec
        return observation_spec

    # ----------------------------------------------------------------- queue state
    def _allocate(self, data: TensorDictBase) -> None:
        """Creates the ring buffers for this batch (called at the first reset)."""
        batch_shape = data.batch_size
        device = data.device
        if device is None:
            device = data.get(self.in_keys[0]).device
        self._batch_shape = batch_shape
        n_envs = batch_shape.numel()
        self._rows = torch.arange(n_envs, device=device)
        action_spec = self._action_spec()
        action_shape = action_spec.shape[len(batch_shape) :]
        self._action_shape = action_shape
        self._states = [
            torch.zeros(
                n_envs,
                self.window,
                *data.get(k).shape[len(batch_shape) :],
                dtype=data.get(k).dtype,
                device=device,
            )
            for k in self.in_keys
        ]
        reward_spec = self.parent.full_reward_spec[self.parent.reward_key]
        self._reward_ring = torch.zeros(
            n_envs,
            self.window,
            *reward_spec.shape[len(batch_shape) :],
            dtype=reward_spec.dtype,
            device=device,
        )
        self._done_ring = torch.zeros(n_envs, self.window, dtype=torch.bool, device=device)
        self._delay_ring = torch.zeros(n_envs, self.window, dtype=torch.long, device=device)
        self._arrival = torch.full((n_envs, self.window), _NEVER, dtype=torch.long, device=device)
        self._step_index = torch.zeros(n_envs, dtype=torch.long, device=device)
        self._used = torch.full((n_envs,), -1, dtype=torch.long, device=device)
        self._history = torch.zeros(
            n_envs, self.history_length, *action_shape, dtype=action_spec.dtype, device=device
        )
        self._late_count = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.late_states = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.skipped_states = torch.zeros(n_envs, dtype=torch.long, device=device)
        self.unused_at_episode_end = torch.zeros(n_envs, dtype=torch.long, device=device)
        self._last_used_states = [torch.zeros_like(ring[:, 0]) for ring in self._states]
        self._process_state = self.delay.initial_state(n_envs, device)
        if self._generator is None or self._generator.device != torch.device(device):
            seed = self._seed
            if seed is None:
                seed = int(torch.randint(0, 2**62, (), dtype=torch.long))
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(seed)
        self._flat_dtype = action_spec.dtype
        for ring in self._states:
            self._flat_dtype = torch.promote_types(self._flat_dtype, ring.dtype)
        self._reward_key = self.parent.reward_key
        self._done_key = "done"
        self._decided = torch.full((n_envs,), -1, dtype=torch.long, device=device)
        self._noop = self._make_noop(action_spec, action_shape, device)
        self._warmup = torch.ones(n_envs, dtype=torch.bool, device=device)
        self._sent_action: torch.Tensor | None = None
        self._queue_ready = True

    def _make_noop(self, action_spec, action_shape, device) -> torch.Tensor:
        if self.noop_action is None:
            noop = torch.zeros(action_shape, dtype=action_spec.dtype, device=device)
            if isinstance(action_spec, Bounded):
                low = action_spec.space.low.reshape(-1, *action_shape)[0].to(device)
                high = action_spec.space.high.reshape(-1, *action_shape)[0].to(device)
                noop = torch.maximum(torch.minimum(noop, high), low)
        else:
            noop = torch.as_tensor(self.noop_action, dtype=action_spec.dtype, device=device)
            noop = noop.expand(action_shape).clone()
        if self.warmup_action == "random" and not isinstance(action_spec, Bounded):
            raise ValueError(
                "warmup_action='random' needs a bounded action spec (Bounded); "
                f"got {type(action_spec).__name__}. Use warmup_action='noop'."
            )
        return noop

    def _draw_delays(self) -> torch.Tensor:
        delays, self._process_state = self.delay.sample(
            self._rows.numel(), self._generator, self._process_state
        )
        return delays

    def _write(
        self,
        data: TensorDictBase,
        slot: torch.Tensor,
        arrival: torch.Tensor,
        delays: torch.Tensor,
        rows: torch.Tensor,
        reward,
        done,
    ) -> None:
        """Stores the newly generated states of ``rows`` in their ring slot."""
        n_envs = self._rows.numel()
        for ring, key in zip(self._states, self.in_keys, strict=True):
            value = data.get(key)
            ring[rows, slot] = value.reshape(n_envs, *ring.shape[2:])[rows]
        self._arrival[rows, slot] = arrival
        self._delay_ring[rows, slot] = delays
        self._reward_ring[rows, slot] = reward
        self._done_ring[rows, slot] = done

    # ----------------------------------------------------------------- outputs
    def _emit(self, data: TensorDictBase, late: torch.Tensor | None) -> TensorDictBase:
        """Writes the policy's view of step t (after the rule chose ``self._used``)."""
        batch = self._batch_shape
        used, step, rows = self._used, self._step_index, self._rows
        has_used = used >= 0
        slot = used % self.window
        flat_parts = []
        for index, (ring, key, true_key) in enumerate(
            zip(self._states, self.in_keys, self.true_keys, strict=True)
        ):
            data.set(true_key, data.get(key))
            state = ring[rows, slot]
            if late is not None and self.rule.reuses_late_states:
                keep = late.reshape(-1, *([1] * (state.ndim - 1)))
                state = torch.where(keep, self._last_used_states[index], state)
                self._last_used_states[index] = state
            data.set(key, state.reshape(*batch, *state.shape[1:]))
            flat_parts.append(state.reshape(state.shape[0], -1))
        history_steps = (
            step[:, None]
            - self.history_length
            + torch.arange(self.history_length, device=step.device)
        )
        mask = has_used[:, None] & (history_steps >= used[:, None]) & (history_steps >= 0)
        history = self._history
        data.set(self.history_key, history.reshape(*batch, *history.shape[1:]))
        data.set(self.history_mask_key, mask.reshape(*batch, self.history_length))
        data.set(self.age_key, torch.where(has_used, step - used, 0).reshape(*batch, 1))
        masked = history * mask.reshape(*mask.shape, *([1] * len(self._action_shape)))
        flat_parts.append(masked.reshape(masked.shape[0], -1))
        flat = torch.cat([part.to(self._flat_dtype) for part in flat_parts], dim=-1)
        data.set(self.augmented_key, flat.reshape(*batch, flat.shape[-1]))
        data.set(self._info("used_step"), used.reshape(*batch, 1))
        data.set(
            self._info("used_delay"),
            torch.where(has_used, self._delay_ring[rows, slot], 0).reshape(*batch, 1),
        )
        data.set(self._info("late_count"), self._late_count.reshape(*batch, 1))
        data.set(self._info("warmup"), self._warmup.reshape(*batch, 1))
        reward = self._reward_ring[rows, slot]
        data.set(self._info("reward"), reward.reshape(*batch, *reward.shape[1:]))
        data.set(self._info("done"), self._done_ring[rows, slot].reshape(*batch, 1))
        return data

    def _apply_rule(self) -> torch.Tensor | None:
        decision = self.rule.step(self._step_index, self._used, self._arrival, self._rows)
        self._used = decision.used
        self._decided = decision.decided
        self._warmup = decision.used < 0
        if decision.late is not None:
            self._late_count = self._late_count + decision.late
            self.late_states += decision.late
        if decision.skipped is not None:
            self.skipped_states += decision.skipped
        return decision.late

    # ----------------------------------------------------------------- hooks
    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        first = not self._queue_ready or tensordict_reset.batch_size != self._batch_shape
        if first:
            self._allocate(tensordict_reset)
            reset = torch.ones_like(self._step_index, dtype=torch.bool)
        else:
            reset = tensordict.get("_reset", None) if tensordict is not None else None
            if reset is None:
                reset = torch.ones_like(self._step_index, dtype=torch.bool)
            else:
                reset = reset.reshape(self._rows.numel(), -1).any(-1)
        rows = self._rows[reset]
        if not first:
            self.unused_at_episode_end[rows] += (self._step_index - self._decided)[rows]
        self._step_index = torch.where(reset, 0, self._step_index)
        self._used = torch.where(reset, -1, self._used)
        self._decided = torch.where(reset, -1, self._decided)
        self._late_count = torch.where(reset, 0, self._late_count)
        self._arrival[rows] = _NEVER
        for ring in self._states:
            ring[rows] = 0
        self._history = torch.where(
            reset.reshape(-1, *([1] * (self._history.ndim - 1))), 0, self._history
        )
        self._process_state = self.delay.reset_state(self._process_state, reset)
        delays = self._draw_delays()
        zero_reward = torch.zeros_like(self._reward_ring[rows, 0])
        self._write(
            tensordict_reset,
            torch.zeros_like(rows),
            delays[rows],
            delays[rows],
            rows,
            zero_reward,
            False,
        )
        late = self._apply_rule()
        return self._emit(tensordict_reset, late)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        if self._warmup is None:
            raise RuntimeError("DelayedObservation: reset the environment before stepping it")
        n_envs = self._rows.numel()
        flat_action = action.reshape(n_envs, *self._action_shape)
        warmup = self._warmup.reshape(-1, *([1] * len(self._action_shape)))
        if self.warmup_action == "noop":
            replacement = self._noop
        else:
            spec = self._action_spec()
            low = spec.space.low.reshape(-1, *self._action_shape)[0].to(action.device)
            high = spec.space.high.reshape(-1, *self._action_shape)[0].to(action.device)
            uniform = torch.rand(
                flat_action.shape,
                generator=self._generator,
                device=action.device,
                dtype=action.dtype,
            )
            replacement = low + (high - low) * uniform
        executed = torch.where(warmup, replacement, flat_action)
        self._sent_action = executed
        tensordict.set(self.action_key, executed.reshape(action.shape))
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        executed = self._sent_action
        if executed is None:
            executed = tensordict.get(self.action_key).reshape(
                self._rows.numel(), *self._action_shape
            )
        self._sent_action = None
        if self.history_length:
            self._history = torch.cat([self._history[:, 1:], executed[:, None]], dim=1)
        self._step_index = self._step_index + 1
        step, rows = self._step_index, self._rows
        delays = self._draw_delays()
        n_envs = rows.numel()
        reward = next_tensordict.get(self._reward_key).reshape(n_envs, *self._reward_ring.shape[2:])
        done = next_tensordict.get(self._done_key).reshape(n_envs, -1).any(-1)
        self._write(next_tensordict, step % self.window, step + delays, delays, rows, reward, done)
        late = self._apply_rule()
        return self._emit(next_tensordict, late)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(delay={self.delay!r}, rule={self.rule!r}, "
            f"in_keys={self.in_keys}, warmup_action={self.warmup_action!r})"
        )
