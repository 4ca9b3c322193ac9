"""The delay proxy: a user-space UDP relay that delays, reorders and drops datagrams.

``python -m torchrl_delay.network.proxy --port P --plant HOST:PORT --agent HOST:PORT
[--state-delay kind=uniform,low=0,high=5 | --state-trace delays.csv] [--unit ticks|ms]
[--drop 0.01] [--record latencies.csv]``

Datagrams from the plant go to the agent, every other datagram to the plant. Each ``STATE``
is held for a latency drawn from a delay process of the library (one draw per state, in the
order the plant sent them, so a [`TraceDelay`][torchrl_delay.delays.TraceDelay] is walked as the
``DelayedObservation`` transform walks it) and dropped with probability ``--drop``; each
``ACTION`` likewise with ``--action-delay`` and ``--action-drop``. Control datagrams
(``STATUS``, ``TICK``, ``RESET``) pass at once and in order: they are the plant's clock.
Held datagrams leave in order of release, so they overtake each other (reordering).

Latencies in ticks (``--unit ticks``, the default) become time as follows. A state delayed by
d ticks must be usable at tick n + d and not before: the agent decides at tick k once the
plant's ``STATUS`` of tick k reached it, so the proxy holds the state (d - 1/2) periods (0 for
d = 0) in real time, and in stepped mode releases it just before it forwards the ``STATUS``
of tick n + d. An action chosen at tick t and delayed by d ticks is applied at tick t + d + 1:
held d periods, or released just before the ``TICK`` of t + d + 1.

``--record`` writes one CSV row per delivered state: its episode, step and tick, the drawn
delay, the time it was held, the latency since the plant sent it (ms), and ``ticks``, the
tick delay it was delivered with: (the tick of the next ``STATUS`` forwarded after it) - n.
[TraceDelay.from_csv(path, column="ticks")][torchrl_delay.delays.TraceDelay.from_csv]
reads it back: measure a link, then train on what you measured.
"""

from __future__ import annotations

import argparse
import csv
import heapq
import itertools
import json
import signal
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import torch

from torchrl_delay.checks import OneLineParser
from torchrl_delay.delays import DelayProcess, TraceDelay
from torchrl_delay.network.plant import CLOCKS, check_writable
from torchrl_delay.network.protocol import Kind, MalformedDatagram, decode
from torchrl_delay.network.sockets import (
    LOOPBACK,
    Address,
    bind_udp,
    parse_address,
    receive,
    resolve,
    send,
)

__all__ = ["UNITS", "DelayProxy", "ProxyConfig", "main", "parse_delay"]

UNITS = ("ticks", "ms")
RECORD_COLUMNS = ("episode", "step", "tick", "drawn", "held_ms", "latency_ms", "ticks")


def parse_delay(text: str | None, what: str = "delay") -> DelayProcess | None:
    """``kind=uniform,low=0,high=5`` (the keys of ``configs/delay``) as a delay process;
    ``what`` (e.g. ``--state-delay``) names the argument in every error."""
    if text is None or text in ("", "none"):
        return None
    from torchrl_delay.training.config import delay_process

    values: dict = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{what}: {item!r} in {text!r} is not KEY=VALUE; allowed: e.g. "
                             "kind=uniform,low=0,high=5")
        try:
            values[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            values[key.strip()] = value.strip()
    values.setdefault("name", values.get("kind", "delay"))
    try:
        return delay_process(values)
    except ValueError as error:  # the schema's message, with the argument it came from
        raise ValueError(f"{what}: {error}") from None


@dataclass
class ProxyConfig:
    plant: Address
    agent: Address
    port: int = 0
    host: str = LOOPBACK
    state_delay: DelayProcess | None = None
    action_delay: DelayProcess | None = None
    unit: str = "ticks"
    period: float = 0.02
    clock: str = "realtime"
    drop: float = 0.0
    action_drop: float = 0.0
    duplicate: float = 0.0
    seed: int = 0
    record: Path | None = None
    summary: Path | None = None
    max_seconds: float = 3600.0
    idle_timeout: float = 30.0

    @classmethod
    def from_namespace(cls, args: argparse.Namespace, **given: Any) -> ProxyConfig:
        """The config of the command line's options: each field from the option of its name
        (``--max-ticks`` for ``max_ticks``), ``given`` for the fields parsed otherwise."""
        return cls(**{f.name: getattr(args, f.name) for f in fields(cls) if f.name not in given},
                   **given)

    def __post_init__(self):
        if self.unit not in UNITS:
            raise ValueError(f"unit: got {self.unit!r}; allowed: {UNITS}")
        if self.clock not in CLOCKS:
            raise ValueError(f"clock: got {self.clock!r}; allowed: {CLOCKS}")
        if self.clock == "stepped" and self.unit != "ticks":
            raise ValueError("unit: 'ms' needs a wall clock; the stepped clock counts ticks "
                             "(allowed there: 'ticks')")
        for name in ("drop", "action_drop", "duplicate"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}; allowed: 0 <= p < 1")
        if not self.period > 0:
            raise ValueError(f"period: got {self.period!r}; allowed: seconds > 0")
        for name in ("max_seconds", "idle_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}; allowed: seconds > 0")
        if isinstance(self.plant, str):  # the command line's addresses
            self.plant = parse_address(self.plant, "--plant")
        if isinstance(self.agent, str):
            self.agent = parse_address(self.agent, "--agent")
        for name in ("record", "summary"):  # found unwritable now, not at exit
            if getattr(self, name) is not None:
                check_writable(Path(getattr(self, name)), name)


class _Channel:
    """One direction's delay process, its memory and its drop draws."""

    def __init__(self, process: DelayProcess | None, drop: float, generator: torch.Generator):
        self.process, self.drop, self.generator = process, drop, generator
        self.memory = None if process is None else process.initial_state(1, torch.device("cpu"))

    def draw(self) -> tuple[int, bool]:
        """(delay, dropped) for the next datagram."""
        delay = 0
        if self.process is not None:
            delays, self.memory = self.process.sample(1, self.generator, self.memory)
            delay = int(delays[0])
        dropped = self.drop > 0 and float(torch.rand((), generator=self.generator)) < self.drop
        return delay, dropped


class DelayProxy:
    """The relay (see the module docstring)."""

    def __init__(self, config: ProxyConfig):
        self.config = config
        self.generator = generator = torch.Generator().manual_seed(config.seed)
        self.states = _Channel(config.state_delay, config.drop, generator)
        self.actions = _Channel(config.action_delay, config.action_drop, generator)
        self.sock = bind_udp(config.host, config.port, "proxy")
        self.port = self.sock.getsockname()[1]
        # (release time or tick, order, payload, destination, record row)
        self.held: list[tuple[float, int, bytes, Address, dict | None]] = []
        self.held_actions: list[tuple[float, int, bytes, Address, dict | None]] = []
        self.order = itertools.count()
        self.last_status_tick = -1  # the tick of the last STATUS forwarded to the agent
        self.counts = {"states": 0, "states_dropped": 0, "actions": 0, "actions_dropped": 0,
                       "control": 0, "malformed": 0, "forward_failures": 0, "delivered": 0,
                       "duplicated": 0}
        self.rows: list[dict] = []
        self.stopping = False  # set by stop(), from another thread

    # --------------------------------------------------------------- holding
    def _due(self, tick: int, periods: float, delay: int) -> float:
        """When a datagram leaves: at ``tick`` (stepped), after ``periods`` control periods
        (a delay in ticks), or after ``delay`` ms."""
        if self.config.clock == "stepped":
            return tick
        if self.config.unit == "ticks":
            return time.monotonic() + periods * self.config.period
        return time.monotonic() + delay / 1000.0

    def _hold_state(self, payload: bytes, message) -> None:
        self.counts["states"] += 1
        delay, dropped = self.states.draw()
        if dropped:
            self.counts["states_dropped"] += 1
            return
        row = {"episode": message.episode, "step": message.step, "tick": message.tick,
               "drawn": delay, "received": time.monotonic(), "sent": message.time}
        due = self._due(message.tick + delay, max(delay - 0.5, 0.0), delay)
        heapq.heappush(self.held, (due, next(self.order), payload, self.config.agent, row))
        if self.config.duplicate > 0 and float(
                torch.rand((), generator=self.generator)) < self.config.duplicate:
            self.counts["duplicated"] += 1  # a second copy, released with the first
            heapq.heappush(self.held, (due, next(self.order), payload, self.config.agent, None))

    def _hold_action(self, payload: bytes, message) -> None:
        self.counts["actions"] += 1
        delay, dropped = self.actions.draw()
        if dropped:
            self.counts["actions_dropped"] += 1
            return
        # applied at tick t + d + 1: released before that TICK, or held d periods
        due = self._due(message.tick + delay + 1, float(delay), delay)
        heapq.heappush(self.held_actions, (due, next(self.order), payload, self.config.plant,
                                           None))

    def _release(self, queue: list, until: float) -> None:
        while queue and queue[0][0] <= until:
            _, _, payload, destination, row = heapq.heappop(queue)
            if not send(self.sock, payload, destination):
                self.counts["forward_failures"] += 1
                continue
            if row is not None:
                now = time.monotonic()
                self.counts["delivered"] += 1
                row.update(held_ms=1000 * (now - row.pop("received")),
                           latency_ms=1000 * (now - row.pop("sent")),
                           ticks=self.last_status_tick + 1 - row["tick"])
                self.rows.append(row)

    # --------------------------------------------------------------- relaying
    def handle(self, payload: bytes, source: Address) -> None:
        try:
            message = decode(payload)
        except MalformedDatagram:
            self.counts["malformed"] += 1
            return
        stepped = self.config.clock == "stepped"
        from_plant = message.kind in (Kind.STATE, Kind.STATUS)
        expected = self.config.plant if from_plant else self.config.agent
        if resolve(source) != resolve(expected):
            self.counts["malformed"] += 1  # the plant's kinds from the plant, the rest from
            return  # the agent: a datagram from anyone else is forged or lost its way
        if message.kind is Kind.STATE:
            self._hold_state(payload, message)
        elif message.kind is Kind.ACTION:
            self._hold_action(payload, message)
        else:
            self.counts["control"] += 1
            if message.kind is Kind.STATUS:
                if stepped:
                    self._release(self.held, message.tick)
                else:
                    self._release(self.held, time.monotonic())
                self.last_status_tick = max(self.last_status_tick, message.tick)
                destination = self.config.agent
            else:
                if stepped and message.kind is Kind.TICK:
                    self._release(self.held_actions, message.tick)
                destination = self.config.plant
            if not send(self.sock, payload, destination):
                self.counts["forward_failures"] += 1

    def run(self) -> dict:
        """Relays until stopped, idle or out of time; the record and the summary are written
        on every way out, an exception included."""
        try:
            self._relay()
        finally:
            summary = self.finish()
        return summary

    def _relay(self) -> None:
        config, began, last = self.config, time.monotonic(), time.monotonic()
        while not self.stopping and time.monotonic() - began < config.max_seconds:
            timeout = 0.05
            if config.clock == "realtime":
                pending = [q[0][0] for q in (self.held, self.held_actions) if q]
                if pending:
                    timeout = min(timeout, max(min(pending) - time.monotonic(), 0.0))
            for payload, source in receive(self.sock, timeout):
                last = time.monotonic()
                self.handle(payload, source)
            if config.clock == "realtime":
                self._release(self.held, time.monotonic())
                self._release(self.held_actions, time.monotonic())
            if time.monotonic() - last > config.idle_timeout:
                break
            if len(self.rows) >= 4096:
                self.flush()

    def flush(self) -> None:
        """Appends the recorded rows to ``record`` (header once)."""
        if self.config.record is None:
            self.rows.clear()
            return
        path = Path(self.config.record)
        new = not path.exists() or path.stat().st_size == 0
        with path.open("a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=RECORD_COLUMNS, extrasaction="ignore")
            if new:
                writer.writeheader()
            for row in self.rows:
                writer.writerow({k: (f"{v:.3f}" if isinstance(v, float) else v)
                                 for k, v in row.items()})
        self.rows.clear()

    def finish(self) -> dict:
        self.flush()
        summary = {**self.counts, "held_at_exit": len(self.held) + len(self.held_actions)}
        if self.config.summary is not None:
            Path(self.config.summary).write_text(json.dumps(summary, indent=2))
        return summary

    def stop(self) -> None:
        """Ends [`run`][torchrl_delay.network.proxy.DelayProxy.run] within 50 ms (thread-safe)."""
        self.stopping = True

    def close(self) -> None:
        self.sock.close()


def arguments() -> argparse.ArgumentParser:
    """The command line's options."""
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", required=True, help="HOST:PORT of the plant")
    parser.add_argument("--agent", required=True, help="HOST:PORT of the agent")
    parser.add_argument("--host", default=LOOPBACK)
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument("--state-delay", default=None, help="e.g. kind=uniform,low=0,high=5")
    parser.add_argument("--state-trace", type=Path, default=None, help="CSV of delays")
    parser.add_argument("--trace-column", default="ticks")
    parser.add_argument("--action-delay", default=None)
    parser.add_argument("--unit", choices=UNITS, default="ticks")
    parser.add_argument("--period", type=float, default=0.02)
    parser.add_argument("--clock", choices=CLOCKS, default="realtime")
    parser.add_argument("--drop", type=float, default=0.0)
    parser.add_argument("--action-drop", type=float, default=0.0)
    parser.add_argument("--duplicate", type=float, default=0.0,
                        help="probability that a state is delivered twice")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--record", type=Path, default=None)
    parser.add_argument("--summary", type=Path, default=None)
    parser.add_argument("--max-seconds", type=float, default=3600.0)
    parser.add_argument("--idle-timeout", type=float, default=30.0)
    return parser


def main(argv: list[str] | None = None) -> dict:
    parser = arguments()
    args = parser.parse_args(argv)
    if args.state_delay is not None and args.state_trace is not None:
        parser.error("--state-delay and --state-trace: give one of them")
    try:
        state_delay = (TraceDelay.from_csv(args.state_trace, args.trace_column)
                       if args.state_trace is not None
                       else parse_delay(args.state_delay, "--state-delay"))
        proxy = DelayProxy(ProxyConfig.from_namespace(
            args, state_delay=state_delay,
            action_delay=parse_delay(args.action_delay, "--action-delay")))
    except (ValueError, OSError) as error:  # a bad argument, a port in use: one line
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    # SIGTERM and SIGINT end the run within 50 ms, and the record and summary are written
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: proxy.stop())
    print(json.dumps({"ready": "proxy", "port": proxy.port}), flush=True)
    try:
        return proxy.run()
    finally:
        proxy.close()


if __name__ == "__main__":
    main()
