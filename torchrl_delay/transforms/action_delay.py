"""Action delay: the actuator applies the most recent action that has arrived.

The action a_t sent at step t draws a delay e_t from a delay process and reaches the actuator
at step t + e_t. At each step the environment applies a_k with the largest k among the actions
that have arrived by then (an older action arriving late never overrides a newer one); before
any has arrived it applies ``initial_action`` (a no-op by default).

The policy sees the actions it sent and which may still be in flight, under
``"pending_actions"``: a_{t-D}, ..., a_{t-1} (D the process's maximum delay, oldest first,
no-ops before the episode started). Under a constant delay D the pair (s_t, pending actions) is
exactly the augmented state x_{t+D} = (s_t, a_t, ..., a_{t+D-1}) of the observation-delay MDP
with delay D, once the actions are renamed a'_j = a_{j+D} (the action sent at j is the one the
plant applies at j + D): the equivalence of observation and action delay the paper cites
(tested in ``tests/test_action_delay.py``). The action the environment applied at step t is
written to ``"actuator_action"`` (the initial action at reset).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_delay.delays import DelayProcess
from torchrl_delay.transforms._common import (
    SeededTransform,
    action_history_spec,
    check_seed,
    default_action,
    outside_env_error,
    reset_rows_mask,
    seeded_generator,
    transforms_of,
)
from torchrl_delay.transforms._queue import ArrivalQueue
from torchrl_delay.transforms.rules import LatestRule

__all__ = ["DelayedAction"]


class DelayedAction(SeededTransform):
    """Random (or constant) action delays with a most-recent-arrival actuator.

    Args:
        delay: the action delay process.
        initial_action: applied until the first action arrives; defaults to zeros clipped
            into the action bounds.
        pending_key: where the last D sent actions go.
        applied_key: where the action the environment applied goes.
        seed: seeds the transform's generator (see ``DelayedObservation``).

    Examples:
        Under a constant action delay of 2 the actuator applies a_{t-2}, and the initial
        no-op until the first action arrives:

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import ConstantDelay, DelayedAction
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = TransformedEnv(StepIndexEnv(), DelayedAction(ConstantDelay(2)))
        >>> def policy(td):  # a_t = (t + 1) / 8, t the observation
        ...     return td.set("action", (td["observation"] + 1) / 8)
        >>> data = env.rollout(5, policy)
        >>> data["action"].flatten().tolist()  # sent
        [0.125, 0.25, 0.375, 0.5, 0.625]
        >>> data["next", "actuator_action"].flatten().tolist()  # applied
        [0.0, 0.0, 0.125, 0.25, 0.375]
        >>> data["next", "pending_actions"][-1].flatten().tolist()  # a_3, a_4: in flight
        [0.5, 0.625]
    """

    invertible = True
    #: the privileged entry's name at the default key
    #: ([`privileged_keys`][torchrl_delay.transforms.action_delay.DelayedAction.privileged_keys])
    privileged_defaults: tuple[str, ...] = ("actuator_action",)

    @property
    def privileged_keys(self) -> list[NestedKey]:
        """The entries a policy must not read: the action the actuator applied (with the
        sent actions it reveals the realised action delays)."""
        return [self.applied_key]

    def __init__(
        self,
        delay: DelayProcess,
        *,
        initial_action: float | torch.Tensor | None = None,
        pending_key: NestedKey = "pending_actions",
        applied_key: NestedKey = "actuator_action",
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
        self._seed = check_seed(seed)
        self._generator: torch.Generator | None = None
        self._ready = False
        self._arrival_rule = LatestRule()

    def transform_observation_spec(self, observation_spec):
        outside_env_error(self)
        batch = observation_spec.shape
        action_spec = self._action_spec()
        observation_spec[self.pending_key] = action_history_spec(
            action_spec, batch, self.pending_length
        )
        observation_spec[self.applied_key] = action_spec.clone()
        return observation_spec

    def _allocate(self, data: TensorDictBase) -> None:
        self._check_order()
        batch_shape = data.batch_size
        action_spec = self._action_spec()
        device = action_spec.device
        n_envs = batch_shape.numel()
        action_shape = action_spec.shape[len(batch_shape) :]
        self._batch_shape, self._action_shape, self._n_envs = batch_shape, action_shape, n_envs
        self._action_key = self.parent.action_key
        self._reset_key, _ = self._parent_keys()
        self._initial = default_action(
            action_spec, action_shape, device, self.initial_action, "initial_action"
        )
        self._generator = seeded_generator(self._generator, self._seed, device)
        template = torch.zeros(n_envs, *action_shape, dtype=action_spec.dtype, device=device)
        # Sent actions queue like generated states: the same ring, ticks and latest rule.
        self._queue = ArrivalQueue(
            self.window,
            self.pending_length,
            [template],
            template,
            torch.zeros(n_envs, 1, device=device),
            self.delay,
            self._generator,
            feedback=False,
        )
        # What the actuator applied at the last step (written by the inverse pass).
        self._queue.applied = self._initial.expand(n_envs, *action_shape)
        self._ready = True

    def _emit_pending(self, data: TensorDictBase) -> TensorDictBase:
        pending = self._queue.history
        data.set(self.pending_key, pending.reshape(*self._batch_shape, *pending.shape[1:]))
        return data

    def _reset(self, tensordict, tensordict_reset):
        first = self._begin(tensordict_reset)
        queue = self._queue
        reset = reset_rows_mask(tensordict, self._n_envs, queue.start.device, first,
                                self._reset_key)
        queue.begin_episodes(reset, first)
        # Before the episode, the pending actions are the initial action.
        queue.history = torch.where(
            reset.reshape(-1, *([1] * (queue.history.ndim - 1))), self._initial, queue.history
        )
        initial = self._initial.expand(*self._batch_shape, *self._action_shape).clone()
        tensordict_reset.set(self.applied_key, initial)
        return self._emit_pending(tensordict_reset)

    def _reset_on_native_autoreset(self, tensordict, tensordict_reset):
        # An env that resets itself inside step: the same per-environment reset (the reset
        # mask comes through the usual reset keys).
        return self._reset(tensordict, tensordict_reset)

    def _check_order(self) -> None:
        """Refuses an observation delay between the env and this transform: its inverse pass
        would then see the applied actions, not the sent ones, and hand the realised action
        delays to the policy through its action history."""
        from torchrl_delay.transforms.observation_delay import DelayedObservation

        inner = [type(t).__name__ for t in transforms_of(self.parent)
                 if isinstance(t, DelayedObservation)]
        if inner:
            raise ValueError(
                f"DelayedAction comes after {inner[0]} here; the observation delay's action "
                "history must hold the sent actions, so the action delay goes first (nearer "
                "the environment): Compose(DelayedAction(...), DelayedObservation(...))"
            )

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        outside_env_error(self)  # a clone, a replay buffer's transform: no env
        if not self._ready:
            raise RuntimeError("DelayedAction: reset the environment before stepping it")
        queue = self._queue
        action = tensordict.get(self._action_key)
        sent = action.reshape(self._n_envs, *self._action_shape)
        queue.record([sent], queue.draw_delays(), None, None)
        decision = queue.decide(self._arrival_rule)
        (applied,) = queue.used_values(decision)
        if decision.no_state is not None:  # nothing arrived yet: the initial action
            nothing = decision.no_state.reshape(-1, *([1] * len(self._action_shape)))
            applied = torch.where(nothing, self._initial, applied)
        queue.push_action(sent)
        queue.applied = applied
        tensordict.set(self._action_key, applied.reshape(action.shape))
        return tensordict.exclude(self.pending_key, self.applied_key)

    def _step(self, tensordict, next_tensordict):
        self._queue.tick += 1
        applied = self._queue.applied
        next_tensordict.set(
            self.applied_key, applied.reshape(*self._batch_shape, *self._action_shape)
        )
        return self._emit_pending(next_tensordict)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(delay={self.delay!r})"
