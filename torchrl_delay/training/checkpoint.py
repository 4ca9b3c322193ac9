"""Atomic checkpoints: write to a temporary file, flush it to disk, then rename.

A run killed at any moment leaves either the previous checkpoint or the new one, never a
half-written file, because ``os.replace`` is atomic on POSIX file systems. A write that
fails (a full disk, a folder made read-only) removes its temporary file and raises a
`WriteError` naming the file; the previous file is untouched,
so the run resumes from it once the disk has room.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import torch
from tensordict import TensorDict
from torchrl.data import ReplayBuffer

from torchrl_delay.checks import WriteError

__all__ = ["atomic_save", "atomic_write_json", "atomic_write_text", "buffer_state", "load",
           "restore_buffer"]


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """``write`` into a temporary file beside ``path``, flushed to disk (fsync), then renamed
    over ``path``: a crash leaves the old file or the new one, never half of either."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except (OSError, RuntimeError) as error:
        if isinstance(error, RuntimeError) and not _torch_write_failure(error):
            raise  # a bug, not the disk
        tmp.unlink(missing_ok=True)
        raise WriteError(f"cannot write {path} ({_reason(error)}; "
                         f"{_free_space(path.parent)}); the previous file is kept: free space "
                         "or fix the folder, then run the same command to resume") from None
    except BaseException:  # Ctrl-C mid-write: no temporary file left behind either
        tmp.unlink(missing_ok=True)
        raise


def _torch_write_failure(error: RuntimeError) -> bool:
    """Whether torch.save's RuntimeError is a failed write (its zip writer's words)."""
    text = str(error)
    return any(words in text for words in ("unexpected pos", "file write failed",
                                           "PytorchStreamWriter failed"))


def _reason(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return "the write failed: " + str(error).strip().splitlines()[-1][:120]


def _free_space(folder: Path) -> str:
    try:
        return f"{shutil.disk_usage(folder).free / 2**20:.0f} MiB free there"
    except OSError:
        return "free space unknown"


def atomic_save(obj: Any, path: Path) -> None:
    """``torch.save`` to ``path`` atomically (`_atomic_write`)."""
    _atomic_write(path, lambda handle: torch.save(obj, handle))


def atomic_write_json(obj: Any, path: Path) -> None:
    """``obj`` as indented JSON to ``path`` atomically (`_atomic_write`)."""
    text = json.dumps(obj, indent=2, default=str) + "\n"
    _atomic_write(path, lambda handle: handle.write(text.encode()))


def atomic_write_text(text: str, path: Path) -> None:
    """``text`` to ``path`` atomically (`_atomic_write`)."""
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
    """Puts back what `buffer_state` saved, at the same storage indices."""
    if state["size"]:
        buffer.extend(TensorDict(state["data"], batch_size=[state["size"]]))
        if "writer" in state:
            buffer.writer.load_state_dict(state["writer"])
        else:  # checkpoints written before the writer's own state was kept
            buffer.writer.load_state_dict({**buffer.writer.state_dict(),
                                           "_cursor": state["cursor"]})
