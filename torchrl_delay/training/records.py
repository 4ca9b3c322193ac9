"""A run folder's record: what it trained, on which versions, and files read with care.

A run folder says what was trained: ``config.json`` (and the copy inside ``checkpoint.pt``)
holds the config the run trains with. A resume or a re-run asks for a config of its own;
[`config_differences`][torchrl_delay.training.records.config_differences] compares the two, key by
key (nested keys dotted), and [`check_same_run`][torchrl_delay.training.records.check_same_run]
refuses a difference in anything that changes training, naming each key with both values. Changing
``total_frames`` of an unfinished run is the one change allowed, down to the frames it has trained
(and said: extended, or shortened); the keys of `NEUTRAL_KEYS` (where the logs go, progress bars,
thread counts) may change freely.

[`environment`][torchrl_delay.training.records.environment] is what a record says it ran on: the
versions of the libraries that decide the numbers, and the CPU.
[`code_record`][torchrl_delay.training.records.code_record] adds the code: the library's git commit
and, for an agent defined outside the library, its file's SHA-256. A run keeps one such record per
stretch of training (``code_history``: a resume on other code, versions or CPU starts a new entry,
and says so), so a run trained on two code versions says which frames each trained.
[`read_json`][torchrl_delay.training.records.read_json] and
[`read_torch`][torchrl_delay.training.records.read_torch] read a record's files and turn a truncated
or foreign file into one line naming it and what to do.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from collections.abc import Collection, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

from torchrl_delay.training.config import ConfigError

__all__ = ["NEUTRAL_KEYS", "VERSIONED", "RecordError", "check_same_run", "code_changes",
           "code_record", "config_differences", "cpu_model", "environment", "git_commit",
           "read_json", "read_torch"]

#: keys whose value does not change what a run trains: where it writes, how it reports,
#: how many threads compute it, and what the recipe adds to the record
NEUTRAL_KEYS = frozenset({"progress", "resume", "logger", "wandb_project", "threads",
                          "runs_root", "run_dir", "seeds", "variant", "variants", "git_commit",
                          "environment", "code_history"})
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
            if key.split(".")[0] not in NEUTRAL_KEYS and key in new
            and _comparable(key, old[key]) != _comparable(key, new[key])]


def _comparable(key: str, value: Any) -> Any:
    """A value as it is compared: a plugin's ``.py`` path as the file it names (a record
    holds it absolute, an older one relative to the directory it ran in)."""
    if key == "algo.plugin" and isinstance(value, str) and value.endswith(".py"):
        return str(Path(value).resolve())
    return value


def check_same_run(recorded: Mapping[str, Any], requested: Mapping[str, Any], *,
                   run_dir: Path, frames: int, finished: bool) -> str | None:
    """Refuses a request that would train something other than the recorded run.

    ``frames``: what the run has trained. Another ``total_frames``, not below ``frames``,
    extends or shortens an unfinished run (the returned note says which); a finished run is
    never changed. Raises
    [`ConfigError`][torchrl_delay.checks.ConfigError] naming every differing key with both
    values."""
    differences = config_differences(recorded, requested)
    extension = [d for d in differences if d[0] == "total_frames"]
    others = [d for d in differences if d[0] != "total_frames"]
    if extension and not finished and extension[0][2] >= frames and not others:
        _, recorded_total, asked_total = extension[0]
        change = "extended" if asked_total > recorded_total else "shortened"
        return (f"{run_dir}: total_frames {recorded_total} -> {asked_total}: the run is "
                f"{change}; it has {frames} frames and stops at {asked_total}")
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
    """``path``'s JSON, or a [`RecordError`][torchrl_delay.training.records.RecordError] naming it
    (missing or unreadable)."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise RecordError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise RecordError(f"{path}: not readable as JSON ({type(error).__name__}: {error}); "
                          "it is damaged: delete it (the run is then trained or summarised "
                          "again) or restore it from a copy") from None


def read_torch(path: Path, what: str, remedy: str) -> Any:
    """``torch.load`` of ``path``, or a [`RecordError`][torchrl_delay.training.records.RecordError]
    naming it, ``what`` it should be and the ``remedy``."""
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
    """The versions of `VERSIONED`, Python's, the CPU model and its core count."""
    versions = {}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"versions": versions, "python": platform.python_version(), "cpu": cpu_model(),
            "cpu_count": os.cpu_count()}


def git_commit() -> str:
    """HEAD of the library's checkout, with ``-dirty`` when its tracked files differ from
    it; ``unknown`` outside a git checkout."""
    where = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=where, timeout=10).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                 capture_output=True, text=True, cwd=where, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not head:
        return "unknown"
    return f"{head}-dirty" if changed.stdout.strip() else head


def _plugin_source(plugin: str) -> dict[str, str | None]:
    from torchrl_delay.learners.registry import plugin_file

    path = plugin_file(plugin)
    digest = hashlib.sha256(path.read_bytes()).hexdigest() if path and path.is_file() else None
    return {"name": plugin, "file": None if path is None else str(path), "sha256": digest}


def code_record(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """What the run's code is now: ``git_commit``, ``environment`` and, where
    ``algo.plugin`` names an agent's file or module, ``plugin`` (its file and SHA-256)."""
    record: dict[str, Any] = {"git_commit": git_commit(), "environment": environment()}
    plugin = (cfg.get("algo") or {}).get("plugin")
    if plugin:
        record["plugin"] = _plugin_source(str(plugin))
    return record


def code_changes(before: Mapping[str, Any], now: Mapping[str, Any],
                 ignore: Collection[str] = ()) -> list[str]:
    """What differs between two [`code_record`][torchrl_delay.training.records.code_record] entries,
    each as ``what: old -> new``, but for the keys in ``ignore`` (``git_commit``, a package of
    `VERSIONED`, ``python``, ``cpu``, ``plugin``)."""
    changes = []
    if "git_commit" not in ignore and before.get("git_commit") != now.get("git_commit"):
        changes.append(f"git_commit: {before.get('git_commit')} -> {now.get('git_commit')}")
    old_env, new_env = before.get("environment") or {}, now.get("environment") or {}
    old_versions, new_versions = old_env.get("versions") or {}, new_env.get("versions") or {}
    for name in VERSIONED:
        if name not in ignore and old_versions.get(name) != new_versions.get(name):
            changes.append(f"{name}: {old_versions.get(name)} -> {new_versions.get(name)}")
    for key in ("python", "cpu"):
        if key not in ignore and old_env.get(key) != new_env.get(key):
            changes.append(f"{key}: {old_env.get(key)} -> {new_env.get(key)}")
    old_plugin, new_plugin = before.get("plugin") or {}, now.get("plugin") or {}
    if "plugin" not in ignore and old_plugin.get("sha256") != new_plugin.get("sha256"):
        changes.append(f"algo.plugin {new_plugin.get('name') or old_plugin.get('name')}: "
                       f"sha256 {str(old_plugin.get('sha256'))[:12]} -> "
                       f"{str(new_plugin.get('sha256'))[:12]}")
    return changes
