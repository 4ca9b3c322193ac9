"""A run folder's record: what it trained, on which versions, and files read with care.

A run folder says what was trained: ``config.json`` (and the copy inside ``checkpoint.pt``)
holds the config the run trains with. A resume or a re-run asks for a config of its own;
:func:`config_differences` compares the two, key by key (nested keys dotted), and
:func:`check_same_run` refuses a difference in anything that changes training, naming each
key with both values. Extending ``total_frames`` is the one change allowed (and said);
the keys of :data:`NEUTRAL_KEYS` (where the logs go, progress bars, thread counts) may
change freely.

:func:`environment` is what a record says it ran on: the versions of the libraries that
decide the numbers, and the CPU. :func:`read_json` and :func:`read_torch` read a record's
files and turn a truncated or foreign file into one line naming it and what to do.
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

from torchrl_delay.training.config import ConfigError

__all__ = ["NEUTRAL_KEYS", "VERSIONED", "RecordError", "check_same_run", "config_differences",
           "cpu_model", "environment", "read_json", "read_torch"]

#: keys whose value does not change what a run trains: where it writes, how it reports,
#: how many threads compute it, and what the recipe adds to the record
NEUTRAL_KEYS = frozenset({"progress", "resume", "logger", "wandb_project", "threads",
                          "runs_root", "run_dir", "seeds", "variant", "variants", "git_commit",
                          "environment"})
#: the distributions whose versions a record holds (they decide the numbers)
VERSIONED = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "numpy")


class RecordError(ConfigError):
    """A file of a run folder that cannot be read as what it should be."""


def _flat(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(_flat(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def config_differences(recorded: Mapping[str, Any], requested: Mapping[str, Any]
                       ) -> list[tuple[str, Any, Any]]:
    """(key, recorded value, requested value) for every key that changes training and
    differs; keys the record lacks (an older run's) are not compared."""
    old, new = _flat(recorded), _flat(requested)
    return [(key, old[key], new.get(key)) for key in sorted(old)
            if key.split(".")[0] not in NEUTRAL_KEYS and key in new and old[key] != new[key]]


def check_same_run(recorded: Mapping[str, Any], requested: Mapping[str, Any], *,
                   run_dir: Path, frames: int, finished: bool) -> str | None:
    """Refuses a request that would train something other than the recorded run.

    ``frames``: what the run has trained. A larger ``total_frames`` extends an unfinished
    run (the returned note says so); a finished run is never extended. Raises
    :class:`ConfigError` naming every differing key with both values."""
    differences = config_differences(recorded, requested)
    extension = [d for d in differences if d[0] == "total_frames"]
    others = [d for d in differences if d[0] != "total_frames"]
    if extension and not finished and extension[0][2] >= frames and not others:
        return (f"{run_dir}: total_frames {extension[0][1]} -> {extension[0][2]}: the run is "
                f"extended from {frames} frames")
    if not differences:
        return None
    listed = "; ".join(f"{key}: {old!r} recorded, {new!r} asked" for key, old, new in
                       differences)
    if finished:
        why = "it finished with other values"
    elif extension and extension[0][2] < frames:
        why = f"total_frames below the {frames} frames it has trained"
    else:
        why = "a resume goes on with the recorded values"
    raise ConfigError(f"{run_dir}: {why} ({listed}); pass the recorded values to "
                      "resume or re-read it, or choose another run_dir")


def read_json(path: Path) -> Any:
    """``path``'s JSON, or a :class:`RecordError` naming it (missing or unreadable)."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise RecordError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise RecordError(f"{path}: not readable as JSON ({type(error).__name__}: {error}); "
                          "it is damaged: delete it (the run is then trained or summarised "
                          "again) or restore it from a copy") from None


def read_torch(path: Path, what: str, remedy: str) -> Any:
    """``torch.load`` of ``path``, or a :class:`RecordError` naming it, ``what`` it should
    be and the ``remedy``."""
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise RecordError(f"{path}: no such file") from None
    except Exception as error:
        raise RecordError(f"{path}: not a readable {what} ({type(error).__name__}: "
                          f"{str(error).splitlines()[0] if str(error) else 'truncated'}); "
                          f"{remedy}") from None


def cpu_model() -> str:
    """The CPU's model name (Linux: ``/proc/cpuinfo``), else the platform's processor."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict[str, Any]:
    """The versions of :data:`VERSIONED`, Python's, the CPU model and its core count."""
    versions = {}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"versions": versions, "python": platform.python_version(), "cpu": cpu_model(),
            "cpu_count": os.cpu_count()}
