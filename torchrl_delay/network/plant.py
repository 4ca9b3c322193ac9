"""The plant: a gymnasium task stepped at a fixed control period, its states sent over UDP.

``python -m torchrl_delay.network.plant --env InvertedPendulum-v5 --port P --to HOST:PORT``

The plant is the only place the true state lives. At every control tick k it applies the
most recent action that has arrived (the highest agent step of the current episode; the
no-op until one has), steps the task and sends the new state s_n as a ``STATE`` datagram,
then a ``STATUS`` datagram (its tick clock: episode, step, reward, done flags), both to
``--to`` (the delay proxy, or the agent). An episode that ended is followed, at the next tick,
by the reset: s_0 of the next episode, flagged ``RESET``. A ``RESET`` request ends the
current episode the same way.

Two clocks: ``realtime`` (tick k is due at t0 + k * period; how late each tick started is
recorded) and ``stepped`` (the plant advances only on ``TICK`` messages, so the whole path
can be tested deterministically). Every run is bounded: ``--max-ticks``, ``--max-seconds``,
and in stepped mode ``--idle-timeout`` without a tick. At exit it writes ``--summary``
(JSON): ticks, episodes, tick lateness, the actions applied and the datagrams dropped.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import statistics
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from torchrl_delay.checks import OneLineParser
from torchrl_delay.network.protocol import Datagram, Flag, Kind, MalformedDatagram, decode, encode
from torchrl_delay.network.sockets import (
    LOOPBACK,
    Address,
    bind_udp,
    check_resolvable,
    parse_address,
    receive,
    resolve,
    send,
)

__all__ = ["CLOCKS", "Plant", "PlantConfig", "main", "parse_address"]

CLOCKS = ("realtime", "stepped")


#: the most ticks one ``TICK`` may move the stepped clock on (the agent asks for the next)
MAX_TICK_STEP = 64


@dataclass
class PlantConfig:
    env_id: str
    to: Address
    port: int = 0
    host: str = LOOPBACK
    clock: str = "realtime"
    period: float = 0.02
    seed: int = 0
    max_episode_steps: int | None = None
    max_ticks: int = 1_000_000
    max_seconds: float = 3600.0
    idle_timeout: float = 30.0
    summary: Path | None = None

    @classmethod
    def from_namespace(cls, args: argparse.Namespace, **given: Any) -> PlantConfig:
        """The config of the command line's options: each field from the option of its name
        (``--max-ticks`` for ``max_ticks``), ``given`` for the fields parsed otherwise."""
        return cls(**{f.name: getattr(args, f.name) for f in fields(cls) if f.name not in given},
                   **given)

    def __post_init__(self):
        if self.clock not in CLOCKS:
            raise ValueError(f"clock: got {self.clock!r}; allowed: {CLOCKS}")
        if not self.period > 0:
            raise ValueError(f"period: got {self.period!r}; allowed: seconds > 0")
        if self.seed < 0:
            raise ValueError(f"seed: got {self.seed!r}; allowed: an integer >= 0")
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: got {self.max_episode_steps!r}; allowed: "
                             "an integer >= 1, or leave it out (the task's own limit)")
        for name in ("max_ticks", "max_seconds", "idle_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}; allowed: > 0")
        if isinstance(self.to, str):  # the command line's --to
            self.to = parse_address(self.to, "--to")
        if self.summary is not None:
            check_writable(Path(self.summary), "summary")


def check_writable(path: Path, what: str) -> None:
    """Creates ``path`` (empty) now, so that an output that cannot be written is found at
    start, not at exit with the run's record lost."""
    try:
        path.open("a").close()
    except OSError as error:
        raise ValueError(f"{what}: cannot write {path} ({error.strerror})") from None


@dataclass
class PlantCounts:
    ticks: int = 0
    episodes: int = 0
    states_sent: int = 0
    send_failures: int = 0  # the next hop was down (an ICMP error came back)
    actions_received: int = 0
    actions_applied: int = 0  # ticks whose action was the agent's (not the no-op)
    stale_actions: int = 0  # actions of an earlier episode, or older than the one applied
    malformed: int = 0  # unparsable, from another source, or with implausible fields
    lateness: list[float] = field(default_factory=list)  # s each tick started after its due time

    def summary(self, period: float) -> dict:
        late = sorted(self.lateness)
        q99 = late[min(len(late) - 1, math.ceil(0.99 * len(late)) - 1)] if late else 0.0
        return {
            "ticks": self.ticks, "episodes": self.episodes, "states_sent": self.states_sent,
            "send_failures": self.send_failures, "actions_received": self.actions_received,
            "actions_applied": self.actions_applied, "stale_actions": self.stale_actions,
            "malformed": self.malformed, "period_s": period,
            "lateness_median_s": statistics.median(late) if late else 0.0,
            "lateness_p99_s": q99, "lateness_max_s": late[-1] if late else 0.0,
        }


class Plant:
    """One gymnasium task behind a UDP socket (see the module docstring)."""

    def __init__(self, config: PlantConfig):
        self.config = config
        kwargs = {}
        if config.max_episode_steps is not None:
            kwargs["max_episode_steps"] = config.max_episode_steps
        try:
            self.env = gym.make(config.env_id, **kwargs)
        except gym.error.Error as error:  # an unknown id, a missing dependency
            raise ValueError(f"env: got {config.env_id!r}; allowed: a registered gymnasium "
                             f"id, e.g. InvertedPendulum-v5 ({type(error).__name__}: "
                             f"{str(error).splitlines()[0]})") from None
        space = self.env.action_space
        self.noop = np.clip(np.zeros(space.shape), space.low, space.high)
        self.sock = bind_udp(config.host, config.port, "plant")
        self.port = self.sock.getsockname()[1]
        self.counts = PlantCounts()
        self.episode, self.step_index, self.tick = -1, 0, 0
        self.ended = True  # the first tick resets
        self.reset_requested = False
        self.action: np.ndarray | None = None
        self.action_step = -1  # the agent step of self.action
        self.stopping = False  # set by stop(), from another thread

    # --------------------------------------------------------------- the stream
    def _emit(self, state: np.ndarray, reward: float, flags: Flag, applied: int) -> None:
        now = time.monotonic()
        for kind in (Kind.STATE, Kind.STATUS):
            datagram = Datagram(kind, self.episode, self.step_index, self.tick, now, flags,
                                reward, applied, state if kind is Kind.STATE else None)
            if send(self.sock, encode(datagram), self.config.to):
                self.counts.states_sent += kind is Kind.STATE
            else:
                self.counts.send_failures += 1

    def _absorb(self, timeout: float) -> int | None:
        """Reads what arrived; returns the largest ``TICK`` target among it (stepped mode)."""
        target = None
        for payload, source in receive(self.sock, timeout):
            try:
                message = decode(payload)
            except MalformedDatagram:
                self.counts.malformed += 1
                continue
            if resolve(source) != resolve(self.config.to):  # only the peer it sends to
                self.counts.malformed += 1
                continue
            if message.kind is Kind.ACTION:
                self.counts.actions_received += 1
                if not self._plausible_action(message):
                    self.counts.malformed += 1
                    continue
                if message.episode != self.episode or message.step <= self.action_step:
                    self.counts.stale_actions += 1
                    continue
                self.action, self.action_step = message.values, message.step
            elif message.kind is Kind.RESET:
                self.reset_requested |= message.episode == self.episode
            elif message.kind is Kind.TICK:
                if not self.tick < message.tick <= self.tick + MAX_TICK_STEP:
                    # an old tick moves nothing; one far ahead is not the agent's next
                    self.counts.malformed += message.tick > self.tick + MAX_TICK_STEP
                    continue
                target = message.tick if target is None else max(target, message.tick)
            else:
                self.counts.malformed += 1  # a plant receives no states
        return target

    def _plausible_action(self, message: Datagram) -> bool:
        """The agent chose it at a step it has seen (at most the plant's next), with finite
        values of the action's shape."""
        values = message.values
        return (values is not None and values.shape == self.noop.shape
                and bool(np.isfinite(values).all()) and message.step <= self.step_index + 1)

    # --------------------------------------------------------------- one tick
    def advance(self) -> None:
        """Tick k: the reset after an ended (or ended-on-request) episode, else one step."""
        if self.ended or self.reset_requested:
            if self.episode < 0:
                # Seeded as TorchRL's GymEnv.set_seed seeds (a reset with the seed, whose
                # state is discarded), so that seed S gives the initial states a simulated
                # env seeded S gives.
                self.env.reset(seed=self.config.seed)
                self.env.action_space.seed(self.config.seed)
            self.episode += 1
            self.step_index = 0
            state, _ = self.env.reset()
            self.action, self.action_step = None, -1
            self.ended = self.reset_requested = False
            self.counts.episodes += 1
            self._emit(np.asarray(state, dtype=np.float64), 0.0, Flag.RESET, -1)
            return
        applied = self.action_step if self.action is not None else -1
        action = self.noop if self.action is None else np.clip(
            self.action, self.env.action_space.low, self.env.action_space.high)
        self.counts.actions_applied += self.action is not None
        state, reward, terminated, truncated, _ = self.env.step(action.astype(
            self.env.action_space.dtype))
        self.step_index += 1
        flags = (Flag.TERMINATED if terminated else Flag.NONE) | (
            Flag.TRUNCATED if truncated else Flag.NONE)
        self.ended = bool(terminated or truncated)
        self._emit(np.asarray(state, dtype=np.float64), float(reward), flags, applied)

    def run(self) -> dict:
        """Ticks until a bound is reached; returns the summary, written on every way out
        (an exception included)."""
        try:
            self._tick_until_done()
        finally:
            summary = self._finish()
        return summary

    def _tick_until_done(self) -> None:
        config, began = self.config, time.monotonic()
        if config.clock == "realtime":
            self.advance()  # tick 0, at once
        else:
            self.tick = -1  # tick 0 comes with the first TICK message
        last_tick_message = time.monotonic()
        while (not self.stopping and self.tick + 1 < config.max_ticks
               and time.monotonic() - began < config.max_seconds):
            if config.clock == "realtime":
                due = began + (self.tick + 1) * config.period
                while (wait := due - time.monotonic()) > 0:
                    self._absorb(wait)
                self.counts.lateness.append(time.monotonic() - due)
                self.tick += 1
                self.advance()
                continue
            target = self._absorb(0.05)
            if target is None:
                if time.monotonic() - last_tick_message > config.idle_timeout:
                    break
                continue
            last_tick_message = time.monotonic()
            while (self.tick < min(target, config.max_ticks - 1) and not self.stopping
                   and time.monotonic() - began < config.max_seconds):
                self.tick += 1
                self.advance()

    def _finish(self) -> dict:
        config = self.config
        self.counts.ticks = self.tick + 1
        if self.episode >= 0:  # a plant that never ticked has no clock to close
            send(self.sock, encode(Datagram(Kind.STATUS, self.episode, self.step_index,
                                            self.tick, time.monotonic(), Flag.CLOSING)),
                 config.to)
        summary = self.counts.summary(config.period)
        if config.summary is not None:
            Path(config.summary).write_text(json.dumps(summary, indent=2))
        return summary

    def stop(self) -> None:
        """Ends [`run`][torchrl_delay.network.plant.Plant.run] after the current tick
        (thread-safe)."""
        self.stopping = True

    def close(self) -> None:
        self.sock.close()
        self.env.close()


def arguments() -> argparse.ArgumentParser:
    """The command line's options."""
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True, help="gymnasium id, e.g. InvertedPendulum-v5")
    parser.add_argument("--to", required=True, help="HOST:PORT of the proxy or the agent")
    parser.add_argument("--host", default=LOOPBACK)
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument("--clock", choices=CLOCKS, default="realtime")
    parser.add_argument("--period", type=float, default=0.02, help="control period in s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-episode-steps", type=int, default=None)
    parser.add_argument("--max-ticks", type=int, default=1_000_000)
    parser.add_argument("--max-seconds", type=float, default=3600.0)
    parser.add_argument("--idle-timeout", type=float, default=30.0)
    parser.add_argument("--summary", type=Path, default=None)
    return parser


def main(argv: list[str] | None = None) -> dict:
    args = arguments().parse_args(argv)
    try:
        config = PlantConfig.from_namespace(args, env_id=args.env)
        check_resolvable(config.to, "--to")  # else every datagram would fail in silence
        plant = Plant(config)
    except (ValueError, OSError) as error:  # a bad argument or a port in use: one line
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    # SIGTERM and SIGINT end the run at the next tick, so the summary is still written
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: plant.stop())
    print(json.dumps({"ready": "plant", "port": plant.port}), flush=True)
    try:
        return plant.run()
    finally:
        plant.close()


if __name__ == "__main__":
    main()
