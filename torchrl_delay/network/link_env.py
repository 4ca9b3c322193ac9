"""The agent's side of a live link: a TorchRL environment fed by datagrams, not a simulator.

[`LinkEnv`][torchrl_delay.network.link_env.LinkEnv] writes the keys of
[`DelayedObservation`][torchrl_delay.transforms.DelayedObservation] (``observation`` = the used
state s_u, ``action_history``, ``augmented_state``, the mask and age for the normal and latest
rules, ``delay_warmup``, ``delay_late_count``, ...) with the same ring, the same
[usage rules][torchrl_delay.transforms.rules] and the same writer (`AgentViewMixin`), so that a
policy trained in simulation runs on it unchanged. What differs is where the arrivals come from: a
state's arrival tick is the tick at which its datagram reached the agent, not a drawn delay.

The clock. Tick k of the agent is tick k of the plant: the plant announces each tick with a
``STATUS`` datagram, which the proxy forwards at once and in order with the states it
releases. Every datagram the agent reads before the ``STATUS`` of tick k arrived by tick k;
the agent then decides a_k and sends it. A state's generation tick is the one the plant
stamped in it, so no clock needs to be synchronised. When a ``STATUS`` does not come (the
proxy or the plant is down), the agent waits until ``grace`` seconds past the tick's expected
time (real time: one period after the last status it saw, per tick; stepped: ``grace``) and
then moves on by itself: the tick is counted in ``link_timeouts``, its due state is missing
and the rule's fallback applies (``late="reuse"``: the last used state again). After
``dead_after`` seconds without any ``STATUS`` it raises
[`LinkDown`][torchrl_delay.network.link_env.LinkDown].

Rewards and done flags come on time, with the ``STATUS`` of the tick (the plant's clock), as
the transform gives them on time; a terminal state still travels late like every other.

What a missing state becomes:

- *late*: due (conservative: at n + Δ; normal: not arrived by n + D) and not arrived; the
  conservative rule reuses the last used state; the normal rule takes the last used state in
  its place so that it can go on (its age never exceeds D, as in simulation). Counted in
  ``late_states`` (and ``delay_late_count``, this episode).
- a *late arrival*: a datagram for a state already decided (used, late or skipped); dropped,
  counted in ``late_arrivals``. A state late and never arrived is *lost*:
  ``late_states - late_arrivals``, once nothing is in flight.
- *skipped* (latest rule): overtaken by a newer arrival.
- *unused at episode end*: generated after the last decided state of an ended episode.

Duplicates, malformed datagrams and datagrams of another episode are counted and dropped.
Conservation, per [`accounts`][torchrl_delay.network.link_env.LinkEnv.accounts]: every state the
plant sent for an episode the agent took part in is decided (used, late or skipped), unused at an
episode end, or pending.
"""

from __future__ import annotations

import gc
import math
import socket
import time
from collections import deque
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_delay.delays import ConstantDelay, check_non_negative_int
from torchrl_delay.network.plant import CLOCKS
from torchrl_delay.network.protocol import (
    Datagram,
    Flag,
    Kind,
    MalformedDatagram,
    decode,
    encode,
)
from torchrl_delay.network.sockets import (
    LOOPBACK,
    Address,
    bind_udp,
    parse_address,
    receive,
    resolve,
    send,
)
from torchrl_delay.transforms._common import seeded_generator
from torchrl_delay.transforms._queue import ArrivalQueue
from torchrl_delay.transforms._view import AgentViewMixin
from torchrl_delay.transforms.observation_delay import WARMUP_ACTIONS
from torchrl_delay.transforms.rules import ConservativeRule, NormalRule, RuleStep, make_rule

__all__ = ["LINK_INFO", "LINK_RULES", "LinkDown", "LinkEnv"]

LINK_RULES = ("conservative", "normal", "latest")
#: the bookkeeping entries a link can emit (no feedback rings: rewards come with the status)
LINK_INFO = ("warmup", "late_count", "used_step")


def _tick(ticks: int | torch.Tensor) -> int:
    """The one environment's tick, from a rule's shared int or per-environment tensor."""
    return int(torch.as_tensor(ticks).reshape(-1)[0])


class LinkDown(RuntimeError):
    """No ``STATUS`` from the plant for ``dead_after`` seconds."""


class LinkEnv(AgentViewMixin, EnvBase):
    """A TorchRL environment on the agent's side of a plant (see the module docstring).

    Args:
        env_id: the plant's gymnasium task; only its observation and action spaces are read.
        link: where actions, ticks and reset requests go: the proxy, or the plant itself.
        max_delay: Δ of the conservative rule; D (the bound the process promises) for the
            normal and latest rules, which size their history by it.
        rule: ``"conservative"`` (default), ``"normal"`` or ``"latest"``.
        clock: ``"realtime"`` (the plant ticks by itself) or ``"stepped"`` (this env sends a
            ``TICK`` for every step).
        period: the plant's control period in seconds.
        grace: how long past a tick's expected time to wait for its ``STATUS``; defaults to
            half a period in real time and 2 s in stepped mode.
        dead_after: seconds without any ``STATUS`` before
            [`LinkDown`][torchrl_delay.network.link_env.LinkDown] (default 2 s).
        host, port: this env's own address (default loopback, a free port).
        late: ``"reuse"`` (default) or ``"raise"``, for the conservative rule.
        warmup_action, noop_action, info, in_key and the key names: as
            [`DelayedObservation`][torchrl_delay.transforms.DelayedObservation]; ``info`` among
            `LINK_INFO`.
        dtype: the dtype of the states the policy reads (the train recipe's is float32).
        record_arrivals: keep (episode, step, generation tick, arrival tick) of every state
            that arrived, in `arrivals` (the measured delay histogram).
        collect_garbage: at every reset, run Python's full garbage collection and then
            ``gc.freeze()`` the survivors, so that no full pass stalls the control loop inside
            an episode. Measured (``recipes/network_demo.py``, which turns it on): without it,
            a 170 ms full pass fell inside an episode, the agent missed 8 ticks and the pole
            fell. Off by default: it changes the interpreter's collector for the whole
            process, which a library env should not do unasked.
    """

    batch_locked = True

    def __init__(
        self,
        env_id: str,
        link: Address,
        max_delay: int,
        rule: str = "conservative",
        *,
        clock: str = "realtime",
        period: float = 0.02,
        grace: float | None = None,
        dead_after: float = 2.0,
        host: str = LOOPBACK,
        port: int = 0,
        late: str = "reuse",
        warmup_action: str = "noop",
        noop_action: float | torch.Tensor | None = None,
        info: Sequence[str] | None = None,
        in_key: str = "observation",
        history_key: str = "action_history",
        history_mask_key: str = "action_history_mask",
        age_key: str = "state_age",
        augmented_key: str = "augmented_state",
        info_prefix: str = "delay_",
        dtype: torch.dtype = torch.float32,
        record_arrivals: bool = False,
        collect_garbage: bool = False,
        seed: int | None = None,
    ):
        super().__init__(device="cpu", batch_size=torch.Size([]))
        if rule not in LINK_RULES:
            raise ValueError(f"rule: got {rule!r}; allowed: {LINK_RULES}")
        if clock not in CLOCKS:
            raise ValueError(f"clock: got {clock!r}; allowed: {CLOCKS}")
        if warmup_action not in WARMUP_ACTIONS:
            raise ValueError(f"warmup_action: got {warmup_action!r}; allowed: {WARMUP_ACTIONS}")
        if not period > 0:
            raise ValueError(f"period: got {period!r}; allowed: seconds > 0")
        if not dead_after > 0:
            raise ValueError(f"dead_after: got {dead_after!r}; allowed: seconds > 0")
        max_delay = check_non_negative_int(max_delay, "max_delay")
        info = ("warmup", "late_count") if info is None else tuple(info)
        unknown = [name for name in info if name not in LINK_INFO]
        if unknown:
            raise ValueError(f"info: {unknown} are not link entries; allowed: {LINK_INFO}")
        if grace is not None and not grace > 0:
            raise ValueError(f"grace: got {grace!r}; allowed: seconds > 0 (or None)")
        self.link, self.clock, self.period = parse_address(link, "link"), clock, period
        self.grace = (period / 2 if clock == "realtime" else 2.0) if grace is None else grace
        self.dead_after = dead_after
        self.rule = make_rule(rule, max_delay, late=late)
        if isinstance(self.rule, ConservativeRule):
            self.rule.check_arrivals = True  # on a network, any state can be late
        self.max_delay = max_delay
        self.history_length = self.rule.history_length(max_delay)
        self.window = self.rule.window(max_delay)
        self.in_keys, self.true_keys = [in_key], []
        self.history_key, self.history_mask_key = history_key, history_mask_key
        self.age_key, self.augmented_key = age_key, augmented_key
        self.variable_length = not isinstance(self.rule, ConservativeRule)
        self.info, self.info_keys = info, {name: info_prefix + name for name in info}
        self.warmup_action, self.noop_action = warmup_action, noop_action
        self.state_dtype = dtype
        self._seed, self._generator = seed, None

        spaces = gym.make(env_id)
        observation_space, action_space = spaces.observation_space, spaces.action_space
        spaces.close()
        self.state_size = int(np.prod(observation_space.shape))
        self.action_spec = Bounded(
            low=torch.as_tensor(action_space.low, dtype=dtype),
            high=torch.as_tensor(action_space.high, dtype=dtype),
            shape=action_space.shape, dtype=dtype)
        self.reward_spec = Unbounded(shape=(1,), dtype=dtype)
        observation_spec = Composite(
            {in_key: Unbounded(shape=observation_space.shape, dtype=dtype)}, shape=())
        self.observation_spec = self._view_specs(observation_spec, self.action_spec,
                                                 self.reward_spec, torch.Size([]))

        self.sock: socket.socket = bind_udp(host, port, "agent")
        self.address: Address = self.sock.getsockname()[:2]
        self.peer = resolve(self.link)  # every datagram comes from there
        #: the most ticks the plant's clock can move between two statuses: all it can tick
        #: in dead_after, and a window more; a datagram further ahead is not the plant's
        self.max_tick_jump = math.ceil(self.dead_after / self.period) + self.window + 1
        self._inbox: list[Datagram] = []
        self._batch_shape, self._n_envs, self._flat_batch = torch.Size([]), 1, False
        self._action_shape = torch.Size(action_space.shape)
        self._action_dims = len(self._action_shape)
        self._queue: ArrivalQueue | None = None
        self.episode = -1  # the plant episode this env is in (-1: none yet)
        self.episode_over = True
        self.last_status: Datagram | None = None
        self._status_seen_at = time.monotonic()  # local time of the last STATUS
        self._sent: dict[int, torch.Tensor] = {}  # agent step -> the action it sent
        self.record_arrivals = record_arrivals
        self.collect_garbage = collect_garbage
        #: seconds from handing out a tick's view to receiving the action chosen on it (the
        #: policy's time and TorchRL's), the last 100 000 steps
        self.reaction_times: deque[float] = deque(maxlen=100_000)
        self._view_at: float | None = None
        self.arrivals: list[tuple[int, int, int, int]] = []
        self.counts = {"arrived": 0, "late_arrivals": 0, "duplicates": 0, "malformed": 0,
                       "other_episode": 0, "stale_statuses": 0, "link_timeouts": 0,
                       "clock_slips": 0, "late_actions": 0, "decided": 0, "episodes": 0}

    # ----------------------------------------------------------------- the link
    def _send(self, kind: Kind, step: int = 0, tick: int = 0, values=None,
              episode: int | None = None) -> None:
        episode = max(self.episode, 0) if episode is None else episode
        send(self.sock, encode(Datagram(kind, episode, step, tick, time.monotonic(),
                                        values=values)), self.link)

    def _read(self, timeout: float) -> None:
        for payload, source in receive(self.sock, timeout):
            try:
                message = decode(payload)
            except MalformedDatagram:
                self.counts["malformed"] += 1
                continue
            if resolve(source) != self.peer or not self._plausible(message):
                self.counts["malformed"] += 1
                continue
            self._inbox.append(message)

    def _plausible(self, message: Datagram) -> bool:
        """A datagram whose tick or episode lies beyond what the plant can have reached
        since its last status is forged or corrupt: it must not move the clock."""
        last = self.last_status
        if last is None:
            return True
        jump = self.max_tick_jump
        return message.tick <= last.tick + jump and message.episode <= last.episode + jump

    def _until_status(self, accept, deadline: float) -> tuple[list[Datagram], Datagram | None]:
        """Datagrams up to the first ``STATUS`` that ``accept`` takes (in the order they came),
        and that status; ``None`` if none came by ``deadline`` (then every datagram read)."""
        before: list[Datagram] = []
        while True:
            while self._inbox:
                message = self._inbox.pop(0)
                if message.kind is Kind.STATUS:
                    last = self.last_status
                    if last is None or (message.episode, message.tick) >= (last.episode,
                                                                           last.tick):
                        self.last_status, self._status_seen_at = message, time.monotonic()
                    else:  # a stale copy (a duplicate, or overtaken): it moves no clock
                        self.counts["stale_statuses"] += 1
                        continue
                    if accept(message):
                        return before, message
                elif message.kind is Kind.STATE:
                    before.append(message)
                else:
                    self.counts["malformed"] += 1  # an agent receives no actions or ticks
            now = time.monotonic()
            if now - self._status_seen_at > self.dead_after:
                raise LinkDown(
                    f"no STATUS from the plant for {now - self._status_seen_at:.1f} s "
                    f"(dead_after={self.dead_after}) through {self.link[0]}:{self.link[1]}: "
                    "the plant, or the proxy before it, is down")
            if now >= deadline:
                return before, None
            self._read(min(deadline - now, 0.05))

    # ----------------------------------------------------------------- arrivals
    def _arrive(self, messages: list[Datagram]) -> None:
        """Writes the states that arrived by this tick into the ring."""
        queue = self._queue
        tick, start = queue.tick, int(queue.start[0])
        decided = _tick(queue.decided)
        ahead = []
        for message in messages:
            n = message.tick
            if message.episode != self.episode or n < start:
                self.counts["other_episode"] += 1
                continue
            if n > tick:  # generated after this tick (the plant is ahead): keep it
                ahead.append(message)
                continue
            if n <= decided or tick - n >= self.window:
                self.counts["late_arrivals"] += 1
                continue
            slot = n % self.window
            if int(queue.arrival[slot, 0]) <= tick:
                self.counts["duplicates"] += 1
                continue
            if message.values is None or message.values.size != self.state_size:
                self.counts["malformed"] += 1
                continue
            queue.states[0][slot, 0] = torch.as_tensor(message.values).to(self.state_dtype)
            queue.arrival[slot, 0] = tick
            self.counts["arrived"] += 1
            if self.record_arrivals:
                self.arrivals.append((message.episode, message.step, n, tick))
        self._inbox[:0] = ahead

    def _fill_expired(self) -> None:
        """The normal rule's fallback: s_c not arrived by c + D takes the last used state."""
        queue = self._queue
        start = int(queue.start[0])
        used = _tick(queue.used)
        candidate = max(used + 1, start)
        slot = candidate % self.window
        if candidate > queue.tick - self.max_delay or int(queue.arrival[slot, 0]) <= queue.tick:
            return
        last = queue.states[0][used % self.window, 0].clone() if used >= start else 0.0
        queue.states[0][slot, 0] = last
        queue.arrival[slot, 0] = queue.tick
        queue.late_count += 1
        queue.late_states += 1

    def _decide(self, reset: torch.Tensor | None = None) -> RuleStep:
        queue = self._queue
        before = _tick(queue.decided)
        if isinstance(self.rule, NormalRule):
            self._fill_expired()
        decision = queue.decide(self.rule, reset)
        after = _tick(decision.decided)
        self.counts["decided"] += max(after - max(before, int(queue.start[0]) - 1), 0)
        return decision

    # ----------------------------------------------------------------- one tick
    def _expected_deadline(self, tick: int) -> float:
        if self.clock == "stepped" or self.last_status is None:
            return time.monotonic() + self.grace
        ahead = tick - self.last_status.tick
        return self._status_seen_at + ahead * self.period + self.grace

    def _advance(self, executed: torch.Tensor) -> Datagram | None:
        """Moves the ring to the next tick and reads what arrived by it; its status or None."""
        queue = self._queue
        target = queue.tick + 1
        if self.clock == "stepped":
            self._send(Kind.TICK, tick=target)
        states, status = self._until_status(
            lambda m: m.tick >= target or m.episode > self.episode,
            self._expected_deadline(target))
        if status is not None and status.episode == self.episode and status.tick > target:
            # this tick's status never came, a later one did: catch up one tick a step
            self._inbox.insert(0, status)
            self.counts["clock_slips"] += 1
            status = None
        elif status is None:
            self.counts["link_timeouts"] += 1
        if status is not None and status.episode == self.episode:
            applied = status.applied
            step = target - 1 - int(queue.start[0])
            if applied != step:
                self.counts["late_actions"] += 1
                executed = self._sent.get(applied, self._noop) if applied >= 0 else self._noop
                executed = executed.reshape(1, *self._action_shape)
        queue.push_action(executed)
        queue.expect(target)  # s_target is generated now
        self._arrive(states)
        return status

    # ----------------------------------------------------------------- TorchRL hooks
    def _allocate(self) -> None:
        self._generator = seeded_generator(self._generator, self._seed, torch.device("cpu"))
        states = [torch.zeros(1, self.state_size, dtype=self.state_dtype)]
        self._queue = ArrivalQueue(
            self.window, self.history_length, states,
            torch.zeros(1, *self._action_shape, dtype=self.state_dtype),
            torch.zeros(1, 1, dtype=self.state_dtype),
            ConstantDelay(self.max_delay),  # never drawn: arrivals come from the link
            self._generator, feedback=False)
        self._bind_view(states, self.action_spec, torch.device("cpu"))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        first = self._queue is None
        if self.collect_garbage:  # between episodes, not inside one (see the docstring)
            gc.collect()
            gc.freeze()
        if first:
            self._allocate()
            self._status_seen_at = time.monotonic()
        queue = self._queue
        old = self.episode
        if first:  # join a running plant: what it sent before is not ours; end its episode
            self._read(0.0)
            statuses = [m for m in self._inbox if m.kind is Kind.STATUS]
            self._inbox.clear()
            if statuses:
                old = statuses[-1].episode
                if not statuses[-1].flags.done:
                    self._send(Kind.RESET, episode=old)
        elif not self.episode_over:
            self._send(Kind.RESET)  # end the current episode; the plant starts the next
        if self.clock == "stepped":
            self._send(Kind.TICK, tick=(queue.tick + 1) if self.episode >= 0 else 0)
        states, status = self._until_status(
            lambda m: bool(m.flags & Flag.RESET) and m.episode > old,
            time.monotonic() + self.dead_after)
        if status is None:
            raise LinkDown(f"the plant announced no new episode within {self.dead_after} s "
                           f"through {self.link[0]}:{self.link[1]}: is it running?")
        self.episode, self.episode_over = status.episode, False
        self.counts["episodes"] += 1
        self._sent.clear()
        everything = torch.ones(1, dtype=torch.bool)
        queue.restart(status.tick, first)  # the old episode's states reach up to tick - 1
        self._arrive(states)
        data = TensorDict({}, batch_size=[])
        data = self._emit(data, self._decide(everything))
        self._view_at = time.monotonic()
        return self._with_flags(data, Flag.NONE)

    def _with_flags(self, data: TensorDictBase, flags: Flag) -> TensorDictBase:
        terminated = bool(flags & Flag.TERMINATED)
        truncated = bool(flags & Flag.TRUNCATED)
        data.set("terminated", torch.tensor([terminated]))
        data.set("truncated", torch.tensor([truncated]))
        data.set("done", torch.tensor([terminated or truncated]))
        return data

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._queue is None or self.episode_over:
            raise RuntimeError("LinkEnv: reset the environment before stepping it")
        queue = self._queue
        if self._view_at is not None:
            self.reaction_times.append(time.monotonic() - self._view_at)
        executed = self._executed_action(
            tensordict.get("action").detach().reshape(1, *self._action_shape).to(self.state_dtype))
        step = queue.tick - int(queue.start[0])
        self._sent[step] = executed[0].clone()
        self._sent.pop(step - 4 * self.window - 8, None)
        self._send(Kind.ACTION, step=step, tick=queue.tick,
                   values=executed[0].double().numpy())
        status = self._advance(executed)
        flags, reward = Flag.NONE, 0.0
        if status is not None and status.episode == self.episode:
            flags, reward = status.flags, status.reward
        elif status is not None:  # a later episode began: this one ended while the link was down
            flags = Flag.TRUNCATED
            self._inbox.insert(0, status)
        data = TensorDict({}, batch_size=[])
        data = self._emit(data, self._decide())
        data.set("reward", torch.tensor([reward], dtype=self.state_dtype))
        self.episode_over = flags.done
        self._view_at = time.monotonic()
        return self._with_flags(data, flags)

    def _set_seed(self, seed: int | None) -> None:
        self._seed, self._generator = seed, None

    # ----------------------------------------------------------------- accounting
    @property
    def late_states(self) -> int:
        return 0 if self._queue is None else int(self._queue.late_states.sum())

    @property
    def skipped_states(self) -> int:
        return 0 if self._queue is None else int(self._queue.skipped_states.sum())

    def accounts(self) -> dict[str, int]:
        """Where every state of the episodes this env took part in went (running totals)."""
        queue = self._queue
        if queue is None:
            return {"generated": 0}
        decided = _tick(queue.decided)
        pending = 0 if self.episode_over else queue.tick - max(decided, int(queue.start[0]) - 1)
        unused = int(queue.unused_at_episode_end.sum())
        if self.episode_over:  # an ended episode's undecided states are unused, not pending
            unused += queue.tick - max(decided, int(queue.start[0]) - 1)
        late, skipped = self.late_states, self.skipped_states
        return {
            "generated": self.counts["decided"] + unused + pending,
            "used": self.counts["decided"] - late - skipped, "late": late, "skipped": skipped,
            "unused_at_episode_end": unused, "pending": pending,
            "late_arrivals": self.counts["late_arrivals"],
            **{k: v for k, v in self.counts.items() if k not in ("decided", "late_arrivals")},
        }

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.sock.close()
        super().close(raise_if_closed=raise_if_closed)
