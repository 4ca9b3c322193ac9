"""The datagrams that cross the link between the plant and the agent.

Every datagram is one UDP payload, little-endian, with a fixed header::

    magic "TD" | version u8 | kind u8 | episode u32 | step u32 | tick u64 | time f64

``episode`` counts the plant's episodes from 0, ``step`` is the step n inside it (s_n for a
state), ``tick`` the plant's control tick, ``time`` the sender's ``time.monotonic()`` when it
sent the datagram (comparable across processes of one machine only). The body by kind:

- ``STATE`` (plant -> agent, delayed by the proxy): flags u8, reward f64 (r_{n-1}), applied i32
  (the agent step whose action made s_n, -1 for none), n u16, n x f64 (the state).
- ``STATUS`` (plant -> agent, never delayed): the plant's tick clock; the same fields as a
  ``STATE`` without the state. Episode ends and resets are announced here (``flags``).
- ``ACTION`` (agent -> plant): n u16, n x f64; ``step`` is the agent step t it was chosen at.
- ``TICK`` (agent -> plant, stepped mode): advance until the plant's tick is ``tick``.
- ``RESET`` (agent -> plant): end episode ``episode`` and start the next one.

A datagram that does not parse raises
[`MalformedDatagram`][torchrl_delay.network.protocol.MalformedDatagram]; receivers count and drop
it.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

import numpy as np

__all__ = ["HEADER", "MAGIC", "VERSION", "Datagram", "Flag", "Kind", "MalformedDatagram",
           "decode", "encode"]

MAGIC = b"TD"
VERSION = 1
HEADER = struct.Struct("<2sBBIIQd")
_STATUS = struct.Struct("<Bdi")
_COUNT = struct.Struct("<H")
#: the largest vector a datagram carries (a 65 507-byte UDP payload holds more; this is ample)
MAX_VALUES = 4096


class Kind(enum.IntEnum):
    STATE = 1
    STATUS = 2
    ACTION = 3
    TICK = 4
    RESET = 5


class Flag(enum.IntFlag):
    NONE = 0
    TERMINATED = 1
    TRUNCATED = 2
    RESET = 4  # s_n is s_0 of a new episode
    CLOSING = 8  # the plant stops after this tick

    @property
    def done(self) -> bool:
        return bool(self & (Flag.TERMINATED | Flag.TRUNCATED))


class MalformedDatagram(ValueError):
    """A payload that is not a datagram of this protocol (counted and dropped)."""


@dataclass(frozen=True)
class Datagram:
    kind: Kind
    episode: int
    step: int
    tick: int
    time: float
    flags: Flag = Flag.NONE
    reward: float = 0.0
    applied: int = -1
    values: np.ndarray | None = None  # the state (STATE) or the action (ACTION), float64


def encode(datagram: Datagram) -> bytes:
    head = HEADER.pack(MAGIC, VERSION, int(datagram.kind), datagram.episode, datagram.step,
                       datagram.tick, datagram.time)
    body = b""
    if datagram.kind in (Kind.STATE, Kind.STATUS):
        body = _STATUS.pack(int(datagram.flags), datagram.reward, datagram.applied)
    if datagram.kind in (Kind.STATE, Kind.ACTION):
        values = np.ascontiguousarray(datagram.values, dtype="<f8").reshape(-1)
        if values.size > MAX_VALUES:
            raise ValueError(f"values: {values.size} entries; allowed: at most {MAX_VALUES}")
        body += _COUNT.pack(values.size) + values.tobytes()
    return head + body


def decode(payload: bytes) -> Datagram:
    """Parses one datagram; raises
    [`MalformedDatagram`][torchrl_delay.network.protocol.MalformedDatagram] naming what is wrong."""
    if len(payload) < HEADER.size:
        raise MalformedDatagram(f"{len(payload)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, episode, step, tick, sent = HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise MalformedDatagram(f"magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise MalformedDatagram(f"version {version}, expected {VERSION}")
    try:
        kind = Kind(kind)
    except ValueError:
        raise MalformedDatagram(f"unknown kind {kind}") from None
    offset, flags, reward, applied, values = HEADER.size, Flag.NONE, 0.0, -1, None
    try:
        if kind in (Kind.STATE, Kind.STATUS):
            raw_flags, reward, applied = _STATUS.unpack_from(payload, offset)
            flags, offset = Flag(raw_flags), offset + _STATUS.size
        if kind in (Kind.STATE, Kind.ACTION):
            (count,) = _COUNT.unpack_from(payload, offset)
            offset += _COUNT.size
            values = np.frombuffer(payload, dtype="<f8", count=count, offset=offset).copy()
            offset += 8 * count
    except (struct.error, ValueError) as error:
        raise MalformedDatagram(f"truncated {kind.name} body: {error}") from None
    if offset != len(payload):
        raise MalformedDatagram(f"{len(payload) - offset} trailing bytes after a {kind.name}")
    return Datagram(kind, episode, step, tick, sent, flags, reward, applied, values)
