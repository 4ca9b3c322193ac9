"""The observation-delay transform: random arrivals, a usage rule and the augmented state.

Timing contract (``docs/transforms.md``): reset generates s_0; at step t the agent sends a_t and the
environment generates s_{t+1}, r_t and the done flags of that transition. Every generated
state s_n draws a delay d_n and arrives at step n + d_n; its reward and done flags travel
with it. A usage rule (``rules.py``) picks the used state s_u among the arrived ones, and the
policy sees

- ``in_key`` (e.g. ``"observation"``): s_u, the used state (zeros while nothing is usable);
- ``"action_history"``: the last H executed actions a_{t-H}, ..., a_{t-1}, oldest first
  (H = Δ for the conservative rule, the process's maximum delay for the others);
- ``"action_history_mask"``: which of them belong to the augmented state (a_u, ..., a_{t-1});
- ``"state_age"``: t - u (0 while nothing is usable);
- ``"augmented_state"``: x_t = (s_u, a_u, ..., a_{t-1}) as one flat vector, the history's
  masked entries zeroed (for the conservative rule exactly (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1})).

The true current state s_t stays under ``"true_" + in_key`` for learners (BPQL's beta critic);
policies must not read it ([`torchrl_delay.check_policy_keys`][torchrl_delay.check_policy_keys]).
Rewards and done flags stay on time under their usual keys: the episode ends when the environment
ends, and learners keep causality through the replay writer. Bookkeeping entries (prefix
``"delay_"``, see ``info``): ``warmup`` (the policy's action was replaced), ``late_count`` (this
episode), ``used_step`` (u, -1 if none), what arrived with the used state: ``used_delay`` (d_u),
``reward`` (r_{u-1}), ``done`` and ``return`` (r_0 + ... + r_{u-1}, the episode's rewards up
to s_u: what a delayed reward stream has delivered, as DC/AC's environment sends it), and
``drawn``: the delay d_t drawn for the state generated
at this step (instrumentation: the agent cannot know it).

While nothing is usable (the conservative warm-up t < Δ, or before s_0 arrives) the policy's
action is replaced by a no-op or a uniformly random action (``warmup_action``); the executed
action is what enters the history.

Where the state lives: on the module (as ``CatFrames`` keeps its buffers), not in the
tensordict, since a Δ = 20 queue copied into every stored frame would multiply a replay
buffer's size by 21. The ring is indexed by a tick shared by the whole batch (one per
``env.step``), so the conservative rule reads every environment's s_{t-Δ} with one slice:
O(1) a step, no gather, and no Python loop over environments or over the queue. Partial resets
record the tick at which each environment's episode started.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite

from torchrl_delay.delays import DelayProcess, check_non_negative_int
from torchrl_delay.transforms._common import (
    SeededTransform,
    check_seed,
    outside_env_error,
    reset_rows_mask,
    seeded_generator,
    warn_statistics_after,
    write_executed_action,
)
from torchrl_delay.transforms._queue import ArrivalQueue
from torchrl_delay.transforms._view import FEEDBACK_ENTRIES, AgentViewMixin
from torchrl_delay.transforms.rules import (
    ConservativeRule,
    FreezeRule,
    LateStateError,
    RuleStep,
    UsageRule,
    make_rule,
)

__all__ = ["DEFAULT_INFO", "INFO_ENTRIES", "WARMUP_ACTIONS", "DelayedObservation"]

WARMUP_ACTIONS = ("noop", "random")
INFO_ENTRIES = ("used_step", "used_delay", "reward", "done", "return", "warmup", "late_count",
                "drawn")
DEFAULT_INFO = ("warmup",)


def _prefixed(prefix: str, key: NestedKey) -> NestedKey:
    if isinstance(key, str):
        return prefix + key
    return (*key[:-1], prefix + key[-1])


class DelayedObservation(AgentViewMixin, SeededTransform):
    """Random observation delays and the agent that copes with them, as one transform.

    Args:
        delay: the delay process (``torchrl_delay.delays``).
        rule: ``"conservative"`` (default), ``"normal"``, ``"latest"``, ``"freeze"`` or a
            [`UsageRule`][torchrl_delay.transforms.rules.UsageRule].
        max_delay: the conservative agent's Δ. Defaults to ``delay.max_delay``. A smaller
            value is a pseudo-maximum (paper Appendix A.2): a state that arrives after its
            step is late, and ``late`` says what happens. For ``"freeze"``, the augmented
            state's maximum length in actions. Ignored by the other rules.
        late: ``"raise"`` (default) or ``"reuse"`` the last used state when a due state has
            not arrived. Every late state is counted (``late_states``, ``late_count``).
        in_keys: observation entries to delay. Defaults to ``["observation"]``.
        warmup_action: ``"noop"`` (default) or ``"random"``: the action executed while nothing
            is usable.
        noop_action: the no-op, broadcast to the action's shape; defaults to zeros clipped
            into the action bounds.
        true_prefix: the true current state of ``in_key`` goes to ``true_prefix + in_key``
            (``"true_observation"``; for a nested key the prefix goes on its last part).
        info_prefix: the prefix of the bookkeeping entries (``"delay_warmup"``, ...).
            Flat keys, not nested groups: each nested group costs TorchRL's step loop about
            45 us a step on a 2-core CPU, against about 10 us for a flat entry.
        info: which bookkeeping entries to emit, among `INFO_ENTRIES`, or ``"all"``.
            Defaults to `DEFAULT_INFO` (``warmup``), plus ``late_count`` when a state can
            be late. ``warmup`` is always emitted: it flags the steps with no x_t, which
            [`CausalWriter`][torchrl_delay.replay.CausalWriter] leaves out. Each entry costs
            time on every step; the feedback entries (``used_delay``,
            ``reward``, ``done``, ``return``, ``drawn``) also a ring.
        check_arrivals: the conservative rule only. ``None`` (default): simulate arrivals and
            check that each due state has arrived only where one can be late (the process
            can exceed Δ). ``True``: always, so that a test or a benchmark measures
            Proposition 3.1 instead of assuming it (a due state found missing is late, as
            ``late`` says). ``False`` is refused where a state can be late.
        variable_length: emit ``state_age`` and ``action_history_mask`` (the normal and
            latest rules' variable-length augmented state). Defaults to ``True`` for those
            rules and ``False`` for the conservative one, whose x_t has a fixed length.
        history_key, history_mask_key, age_key, augmented_key: output entry names.
        seed: seeds the transform's own generator (delays and random warm-up actions);
            defaults to a draw from torch's global generator at the first reset. Inside a
            ``ParallelEnv`` give each worker its own seed, or put the transform outside.
        label: names this transform's environments in its errors, e.g. ``"worker 3"`` where
            each worker of a ``SerialEnv`` or ``ParallelEnv`` has its own transform (a
            transform sees only its own batch, so its "environment 0" is local). Inside a
            ``ParallelEnv`` the error stops the worker and TorchRL reports only that the
            worker died; the worker's traceback with this message goes to stderr.

    Attributes (running totals since the first reset, int64 tensors of shape (B,)):
        late_states: due states that had not arrived (conservative rule).
        skipped_states: states overtaken by a newer arrival and never used (latest and
            freeze rules).
        frozen_steps: steps on which the freeze rule took no action (its no-op executed).
        unused_at_episode_end: states generated after the last decided one when an episode
            ended (still in flight, or not yet due).

    When nothing the agent or the learner reads can depend on the delays (the conservative
    rule, a process that never exceeds Δ, and no feedback entry requested), no delays are
    drawn: by Proposition 3.1 they could not change any output. Ask for ``info="all"`` to
    simulate and inspect every arrival.

    Examples:
        ``StepIndexEnv``'s observation is its own step index, so each entry names the state
        it holds. Under the latest rule, the used state s_u and its age t - u add up to the
        current step t, and the age never exceeds the process's maximum delay:

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import DelayedObservation, UniformDelay
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> transform = DelayedObservation(UniformDelay(1, 3), rule="latest", seed=0)
        >>> env = TransformedEnv(StepIndexEnv(), transform)
        >>> data = env.rollout(20)
        >>> data["augmented_state"].shape  # (s_u, a_{t-3}, a_{t-2}, a_{t-1}), a_{<u} zeroed
        torch.Size([20, 4])
        >>> usable = ~data["delay_warmup"]  # s_0 has arrived
        >>> now = data["true_observation"]  # s_t: for a learner's critic, not for a policy
        >>> bool((data["observation"] + data["state_age"] == now)[usable].all())
        True
        >>> bool((data["state_age"] <= 3).all())
        True
    """

    invertible = True
    _rule_attributes = ("rule",)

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
        true_prefix: str = "true_",
        info_prefix: str = "delay_",
        info: Sequence[str] | str | None = None,
        check_arrivals: bool | None = None,
        variable_length: bool | None = None,
        history_key: NestedKey = "action_history",
        history_mask_key: NestedKey = "action_history_mask",
        age_key: NestedKey = "state_age",
        augmented_key: NestedKey = "augmented_state",
        seed: int | None = None,
        label: str | None = None,
    ):
        if not isinstance(delay, DelayProcess):
            raise ValueError(
                f"delay must be a torchrl_delay.delays.DelayProcess; got {type(delay).__name__}"
            )
        max_delay = check_non_negative_int(
            delay.max_delay if max_delay is None else max_delay, "max_delay"
        )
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
        if isinstance(self.rule, FreezeRule):
            self.rule.bind(delay.min_delay)
        if check_arrivals not in (None, True, False):
            raise ValueError(f"check_arrivals must be None, True or False; got {check_arrivals!r}")
        if isinstance(self.rule, ConservativeRule):
            # A process that never exceeds Δ cannot produce a late state: skip the check,
            # unless asked for it.
            can_be_late = delay.max_delay > self.rule.max_delay
            if check_arrivals is False and can_be_late:
                raise ValueError(
                    f"check_arrivals=False: the delay process reaches {delay.max_delay} > "
                    f"max_delay {self.rule.max_delay}, so states can be late; allowed: None "
                    "or True")
            self.rule.check_arrivals = can_be_late if check_arrivals is None else check_arrivals
            max_delay = self.rule.max_delay
        elif check_arrivals is not None:
            raise ValueError(f"check_arrivals is the conservative rule's; got {check_arrivals!r} "
                             f"with rule {rule!r} (allowed there: None)")
        self.max_delay = max_delay
        self.history_length = self.rule.history_length(delay.max_delay)
        self.window = self.rule.window(delay.max_delay)
        self.warmup_action = warmup_action
        if noop_action is not None and not torch.isfinite(
                torch.as_tensor(noop_action, dtype=torch.float64)).all():
            raise ValueError(f"noop_action must be finite; got {noop_action!r}")
        self.noop_action = noop_action
        self.true_keys = [_prefixed(true_prefix, k) for k in self.in_keys]
        if info is None:
            can_be_late = isinstance(self.rule, ConservativeRule) and self.rule.check_arrivals
            info = (*DEFAULT_INFO, "late_count") if can_be_late else DEFAULT_INFO
        info = INFO_ENTRIES if info == "all" else (info,) if isinstance(info, str) \
            else tuple(info)
        if "warmup" not in info:  # the flag of steps with no x_t is not optional
            info = ("warmup", *info)
        unknown = [name for name in info if name not in INFO_ENTRIES]
        if unknown:
            raise ValueError(f"info entries must be among {INFO_ENTRIES} or 'all'; got {unknown}")
        self.info = info
        self.info_keys = {name: info_prefix + name for name in info}
        self.history_key = history_key
        self.history_mask_key = history_mask_key
        self.age_key = age_key
        if variable_length is None:
            variable_length = not isinstance(self.rule, ConservativeRule)
        self.variable_length = bool(variable_length)
        # Delays are observable unless the conservative rule can never see a late state and
        # no entry reports them.
        self.draws_delays = not (
            isinstance(self.rule, ConservativeRule)
            and not self.rule.check_arrivals
            and not any(name in self.info for name in FEEDBACK_ENTRIES)
        )
        self.augmented_key = augmented_key
        self._seed = check_seed(seed)
        self.label = label
        self._generator: torch.Generator | None = None
        self._ready = False

    # ----------------------------------------------------------------- specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        outside_env_error(self)
        batch = observation_spec.shape
        available = list(observation_spec.keys(True, True))
        for in_key, true_key in zip(self.in_keys, self.true_keys, strict=True):
            if in_key not in available:
                raise KeyError(
                    f"in_keys entry {in_key!r} is not an observation of the environment; "
                    f"available: {available}"
                )
            observation_spec[true_key] = observation_spec[in_key].clone()
        reward_spec = self.parent.full_reward_spec[self.parent.reward_key]
        return self._view_specs(observation_spec, self._action_spec(), reward_spec, batch)

    def _inv_drops_key(self, key: NestedKey) -> bool:
        return key in self._added_keys

    @property
    def _added_keys(self) -> list[NestedKey]:
        """Entries this transform adds to the root tensordict (dropped before the base env)."""
        return [
            self.history_key,
            self.history_mask_key,
            self.age_key,
            self.augmented_key,
            *self.true_keys,
            *self.info_keys.values(),
        ]

    # the running totals live on the queue
    @property
    def late_states(self) -> torch.Tensor:
        return self._queue.late_states

    @property
    def skipped_states(self) -> torch.Tensor:
        return self._queue.skipped_states

    @property
    def frozen_steps(self) -> torch.Tensor:
        return self._queue.frozen_steps

    @property
    def unused_at_episode_end(self) -> torch.Tensor:
        return self._queue.unused_at_episode_end

    # ----------------------------------------------------------------- set-up
    def _allocate(self, data: TensorDictBase) -> None:
        """Creates the queue for this batch (at the first reset)."""
        warn_statistics_after(self)
        batch_shape = data.batch_size
        n_envs = batch_shape.numel()
        action_spec = self._action_spec()
        self._batch_shape, self._n_envs = batch_shape, n_envs
        self._flat_batch = len(batch_shape) == 1  # outputs need no reshape
        self._action_key, self._reward_key = self.parent.action_key, self.parent.reward_key
        self._reset_key, self._done_key = self._parent_keys()
        self._action_shape = action_spec.shape[len(batch_shape) :]
        self._action_dims = len(self._action_shape)
        missing = [k for k in self.in_keys if data.get(k, None) is None]
        if missing:
            raise KeyError(
                f"in_keys entries {missing} are not observations of the environment; "
                f"available: {list(data.keys(True, True))}"
            )
        states = [self._flat(data.get(k)) for k in self.in_keys]
        device = states[0].device
        reward_spec = self.parent.full_reward_spec[self._reward_key]
        self._reward_shape = reward_spec.shape[len(batch_shape) :]
        self._generator = seeded_generator(self._generator, self._seed, device)
        self._queue = ArrivalQueue(
            self.window,
            self.history_length,
            states,
            torch.zeros(n_envs, *self._action_shape, dtype=action_spec.dtype, device=device),
            torch.zeros(n_envs, *self._reward_shape, dtype=reward_spec.dtype, device=device),
            self.delay,
            self._generator,
            feedback=any(name in self.info for name in FEEDBACK_ENTRIES),
        )
        self._bind_view(states, action_spec, device)
        self._ready = True

    # ----------------------------------------------------------------- hooks
    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        first = self._begin(tensordict_reset)
        queue = self._queue
        reset = reset_rows_mask(tensordict, self._n_envs, queue.start.device, first,
                                self._reset_key)
        rows = queue.begin_episodes(reset, first)
        delays = queue.draw_delays(reset)[rows] if self.draws_delays else None
        states = [self._flat(tensordict_reset.get(k)) for k in self.in_keys]
        queue.record(states, delays, 0, False, rows=rows)
        return self._emit(tensordict_reset, self._decide(queue, reset))

    def _reset_on_native_autoreset(self, tensordict, tensordict_reset):
        # An env that resets itself inside step: the same per-environment reset (the reset
        # mask comes through the usual reset keys).
        return self._reset(tensordict, tensordict_reset)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        outside_env_error(self)  # a clone, a replay buffer's transform: no env
        if not self._ready:
            raise RuntimeError("DelayedObservation: reset the environment before stepping it")
        if tensordict.get("_step", None) is not None:
            raise ValueError(
                "DelayedObservation does not support partial steps ('_step' masks): every "
                "environment of the batch must step at every tick"
            )
        action = tensordict.get(self._action_key)
        if action.shape[len(self._batch_shape) :] != self._action_shape:
            raise ValueError(
                f"the action has shape {tuple(action.shape)}; the action spec asks for "
                f"{(*self._batch_shape, *self._action_shape)}"
            )
        executed = self._flat(action)
        if self._queue.no_state is not None:
            executed = self._executed_action(executed)
            replaced = self._unflat(executed)
            write_executed_action(action, replaced, type(self).__name__)
            tensordict.set(self._action_key, replaced)
        self._queue.sent_action = executed
        # The base env needs none of the entries added here; batched envs split every entry
        # of their input per worker, so dropping them saves that work.
        return tensordict.exclude(*self._added_keys)

    def _decide(self, queue, reset: torch.Tensor | None = None) -> RuleStep:
        """The rule's decision at this tick; a late-state error names ``label``'s worker."""
        try:
            return queue.decide(self.rule, reset)
        except LateStateError as error:
            if self.label is None:
                raise
            raise LateStateError(f"{self.label}: {error}") from None

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if next_tensordict.batch_size != self._batch_shape:
            raise ValueError(
                f"the step's batch size {tuple(next_tensordict.batch_size)} does not match the "
                f"batch size {tuple(self._batch_shape)} the queue was built for at reset; use "
                "one DelayedObservation per environment"
            )
        queue = self._queue
        executed = queue.sent_action
        if executed is None:  # _inv_call was bypassed: the root holds the executed action
            executed = self._flat(tensordict.get(self._action_key))
        queue.sent_action = None
        queue.push_action(executed)
        queue.tick += 1
        reward = done = None
        if queue.feedback:
            reward = self._flat(next_tensordict.get(self._reward_key))
            done = self._flat(next_tensordict.get(self._done_key)).reshape(self._n_envs, -1).any(-1)
        states = [self._flat(next_tensordict.get(k)) for k in self.in_keys]
        delays = queue.draw_delays() if self.draws_delays else None
        queue.record(states, delays, reward, done)
        return self._emit(next_tensordict, self._decide(queue))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(delay={self.delay!r}, rule={self.rule!r}, "
            f"in_keys={self.in_keys}, warmup_action={self.warmup_action!r})"
        )
