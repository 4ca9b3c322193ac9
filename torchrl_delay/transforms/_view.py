"""The agent's view of one tick, written from an arrival queue and a rule's decision.

Shared by [`DelayedObservation`][torchrl_delay.transforms.DelayedObservation] (arrivals simulated)
and [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv] (arrivals from a network link), so that a
policy trained on one runs on the other unchanged: the same keys, shapes, dtypes and values.

A class using `AgentViewMixin` sets, before its first ``_emit``: ``_queue`` (an
`ArrivalQueue`), ``_n_envs``, ``_batch_shape``,
``_flat_batch``, ``_action_shape``, ``_action_dims``, the view's key names and ``info``
(as [`DelayedObservation`][torchrl_delay.transforms.observation_delay.DelayedObservation] documents
them), ``true_keys`` (``[]`` where no true state exists), ``history_length``, ``window``,
``max_delay``, ``variable_length``, and calls `_bind_view` once the queue exists.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded

from torchrl_delay.transforms._common import action_bounds, action_history_spec, default_action
from torchrl_delay.transforms.rules import RuleStep, per_env

__all__ = ["FEEDBACK_ENTRIES", "AgentViewMixin"]

#: info entries read from the queue's feedback rings (what travelled with the used state)
FEEDBACK_ENTRIES = ("used_delay", "reward", "done", "return", "drawn")


class AgentViewMixin:
    """Writes x_t, the action history, its mask, the age and the bookkeeping entries."""

    #: the privileged entries' names at the default keys: the true current state
    #: (``true_observation``) and the delay drawn for the state generated at this step
    privileged_defaults: tuple[str, ...] = ("true_observation", "delay_drawn")

    @property
    def privileged_keys(self) -> list:
        """The entries a policy must not read: the true current state (what learners'
        critics read, `true_keys`) and the drawn delay, which the agent cannot know."""
        info_keys = getattr(self, "info_keys", {})
        return [*self.true_keys, *([info_keys["drawn"]] if "drawn" in info_keys else [])]

    # ----------------------------------------------------------------- specs
    def _view_specs(self, observation_spec: Composite, action_spec, reward_spec,
                    batch: torch.Size) -> Composite:
        """Adds the view's entries to ``observation_spec`` (the delayed entries already in)."""
        action_shape = action_spec.shape[len(batch):]
        device = action_spec.device

        def counter():
            return Unbounded(shape=(*batch, 1), dtype=torch.long, device=device)

        def flag():
            return Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=device)

        observation_spec[self.history_key] = action_history_spec(
            action_spec, batch, self.history_length
        )
        if self.variable_length:
            observation_spec[self.history_mask_key] = Binary(
                n=self.history_length, shape=(*batch, self.history_length), dtype=torch.bool,
                device=device,
            )
            observation_spec[self.age_key] = counter()
        flat_size, flat_dtype = self.history_length * action_shape.numel(), action_spec.dtype
        for in_key in self.in_keys:
            spec = observation_spec[in_key]
            flat_size += spec.shape[len(batch):].numel()
            flat_dtype = torch.promote_types(flat_dtype, spec.dtype)
        observation_spec[self.augmented_key] = Unbounded(
            shape=(*batch, flat_size), dtype=flat_dtype, device=device
        )
        info = {
            "used_step": counter(), "used_delay": counter(), "drawn": counter(),
            "late_count": counter(), "warmup": flag(), "done": flag(),
            "reward": Unbounded(shape=reward_spec.shape, dtype=reward_spec.dtype, device=device),
            "return": Unbounded(shape=reward_spec.shape, dtype=reward_spec.dtype, device=device),
        }
        for name in self.info:
            observation_spec[self.info_keys[name]] = info[name]
        return observation_spec

    # ----------------------------------------------------------------- set-up
    def _bind_view(self, states: list[torch.Tensor], action_spec, device) -> None:
        """Caches what every ``_emit`` needs once the queue exists (``states``: templates)."""
        n_envs = self._n_envs
        self._flat_dtype = action_spec.dtype
        for state in states:
            self._flat_dtype = torch.promote_types(self._flat_dtype, state.dtype)
        self._state_sizes = [state[0].numel() for state in states]
        # One vector-valued entry whose dtype x_t keeps: the used state can be a view of x_t.
        self._single_flat_state = (
            len(states) == 1 and states[0].ndim == 2 and states[0].dtype == self._flat_dtype
        )
        self._noop, self._action_low, self._action_high = self._warmup_bounds(action_spec, device)
        # Constant outputs of the conservative steady state: expanded 0-d tensors, so no copy
        # is made and nobody can write into them in place.
        self._full_mask = torch.ones((), dtype=torch.bool, device=device).expand(
            n_envs, self.history_length
        )
        self._no_warmup = torch.zeros((), dtype=torch.bool, device=device).expand(n_envs, 1)
        self._constant_age = torch.tensor(self.max_delay, device=device).expand(n_envs, 1)

    def _warmup_bounds(self, action_spec, device):
        """(no-op action, low, high) for the warm-up replacement."""
        shape = self._action_shape
        low, high = action_bounds(action_spec, shape, device)
        if low is None and self.warmup_action == "random":
            raise ValueError(
                "warmup_action='random' needs a bounded action spec (Bounded); got "
                f"{type(action_spec).__name__}. Use warmup_action='noop'."
            )
        noop = default_action(action_spec, shape, device, self.noop_action, "noop_action")
        return noop, low, high

    def _executed_action(self, wanted: torch.Tensor) -> torch.Tensor:
        """The policy's (B, *action) actions, with the warm-up action where nothing is usable."""
        no_state = self._queue.no_state
        if no_state is None:
            return wanted
        if self.warmup_action == "noop":
            replacement = self._noop
        else:
            uniform = torch.rand(wanted.shape, generator=self._generator, device=wanted.device,
                                 dtype=wanted.dtype)
            replacement = self._action_low + (self._action_high - self._action_low) * uniform
        return torch.where(no_state.reshape(-1, *([1] * self._action_dims)), replacement, wanted)

    # ----------------------------------------------------------------- batch layout
    def _flat(self, value: torch.Tensor) -> torch.Tensor:
        """(*batch, *shape) -> (B, *shape)."""
        if self._flat_batch:
            return value
        return value.reshape(self._n_envs, *value.shape[len(self._batch_shape):])

    def _unflat(self, value: torch.Tensor) -> torch.Tensor:
        """(B, *shape) -> (*batch, *shape)."""
        if self._flat_batch:
            return value
        return value.reshape(*self._batch_shape, *value.shape[1:])

    def _emit(self, data: TensorDictBase, decision: RuleStep) -> TensorDictBase:
        """Writes the policy's view of this tick and the bookkeeping entries."""
        queue, unflat = self._queue, self._unflat
        history = queue.history
        mask, age, full_history = self._augmented_indices(decision)
        if not full_history:
            history = history * mask.reshape(*mask.shape, *([1] * self._action_dims))
        flat_history = history.reshape(self._n_envs, -1)
        feedback: list[torch.Tensor] = []
        if (
            self._single_flat_state
            and isinstance(decision.used, int)
            and (decision.no_state is None and decision.reused is None)
        ):
            # Steady conservative step: concatenate straight from the ring slot; the used
            # state is then a view of x_t (one copy instead of two).
            flat = torch.cat([queue.states[0][decision.used % self.window], flat_history], -1)
            states = [flat[:, : self._state_sizes[0]]]
            if queue.feedback:
                feedback = queue.used_values(decision)[1:]
        else:
            values = queue.used_values(decision)
            states, feedback = values[: len(self.in_keys)], values[len(self.in_keys) :]
            flat_parts = [s if s.ndim == 2 else s.reshape(self._n_envs, -1) for s in states]
            flat = torch.cat([*flat_parts, flat_history], dim=-1)
        if flat.dtype != self._flat_dtype:
            flat = flat.to(self._flat_dtype)
        for index, (key, state) in enumerate(zip(self.in_keys, states, strict=True)):
            if self.true_keys:  # the true current state, for learners
                data.set(self.true_keys[index], data.get(key))
            data.set(key, unflat(state))
        data.set(self.history_key, unflat(queue.history))
        if self.variable_length:
            data.set(self.history_mask_key, unflat(mask))
            data.set(self.age_key, unflat(age))
        data.set(self.augmented_key, unflat(flat))
        if self.info:
            for name, value in self._info(decision, feedback).items():
                data.set(self.info_keys[name], unflat(value))
        return data

    def _info(self, decision: RuleStep, feedback) -> dict[str, torch.Tensor]:
        queue, wanted, info, no_state = self._queue, self.info, {}, decision.no_state
        if "used_step" in wanted:  # u = used tick - start, -1 if nothing is used
            used_step = decision.used - queue.start
            if no_state is not None:
                used_step = torch.where(no_state, -1, used_step)
            info["used_step"] = used_step.unsqueeze(-1)
        if "warmup" in wanted:
            info["warmup"] = self._no_warmup if no_state is None else no_state.unsqueeze(-1)
        if "late_count" in wanted:
            info["late_count"] = queue.late_count.unsqueeze(-1)
        if feedback:
            used_delay, reward, done, returned = feedback
            drawn = queue.delays[queue.tick % queue.window].clone()
            for name, value in (
                ("used_delay", used_delay.unsqueeze(-1)),
                ("reward", reward),
                ("done", done.unsqueeze(-1)),
                ("return", returned),
                ("drawn", drawn.unsqueeze(-1)),
            ):
                if name in wanted:
                    info[name] = value
        return info

    def _augmented_indices(self, decision: RuleStep):
        """(history mask, age t - u of shape (B, 1), whether the whole history is in x_t)."""
        queue = self._queue
        used, no_state, length = decision.used, decision.no_state, self.history_length
        start = queue.start
        if isinstance(used, int) and no_state is None:
            # Conservative steady state: the full history and age Δ.
            return self._full_mask, self._constant_age, True
        used_tick = per_env(used, start)
        # History entry j holds the action executed at tick (tick - length + j).
        action_tick = queue.tick - length + torch.arange(length, device=start.device)
        mask = action_tick >= torch.maximum(used_tick, start)[:, None]
        age = queue.tick - used_tick
        if no_state is not None:
            mask = mask & ~no_state[:, None]
            age = torch.where(no_state, 0, age)
        return mask, age.unsqueeze(-1), False

