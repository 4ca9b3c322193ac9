"""Atomic checkpoints: write to a temporary file, flush it to disk, then rename.

A run killed at any moment leaves either the previous checkpoint or the new one, never a
half-written file, because ``os.replace`` is atomic on POSIX file systems.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import torch
from tensordict import TensorDict
from torchrl.data import ReplayBuffer

__all__ = ["atomic_save", "atomic_write_json", "buffer_state", "load", "restore_buffer"]


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """``write`` into a temporary file beside ``path``, flushed to disk (fsync), then renamed
    over ``path``: a crash leaves the old file or the new one, never half of either."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        write(handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def atomic_save(obj: Any, path: Path) -> None:
    """``torch.save`` to ``path`` atomically (:func:`_atomic_write`)."""
    _atomic_write(path, lambda handle: torch.save(obj, handle))


def atomic_write_json(obj: Any, path: Path) -> None:
    """``obj`` as indented JSON to ``path`` atomically (:func:`_atomic_write`)."""
    text = json.dumps(obj, indent=2, default=str) + "\n"
    _atomic_write(path, lambda handle: handle.write(text.encode()))


def load(path: Path) -> dict[str, Any]:
    return torch.load(path, weights_only=False)


def buffer_state(buffer: ReplayBuffer) -> dict[str, Any]:
    """The filled part of a replay buffer, in storage order, and its write cursor."""
    size = len(buffer)
    data = buffer.storage[:size].clone() if size else None  # a view would save it all
    return {
        "data": None if data is None else data.to_dict(),
        "size": size,
        "writer": buffer.writer.state_dict(),
    }


def restore_buffer(buffer: ReplayBuffer, state: dict[str, Any]) -> None:
    """Puts back what :func:`buffer_state` saved, at the same storage indices."""
    if state["size"]:
        buffer.extend(TensorDict(state["data"], batch_size=[state["size"]]))
        if "writer" in state:
            buffer.writer.load_state_dict(state["writer"])
        else:  # checkpoints written before the writer's own state was kept
            buffer.writer.load_state_dict({**buffer.writer.state_dict(),
                                           "_cursor": state["cursor"]})
