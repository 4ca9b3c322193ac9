"""Evaluating a saved policy, with an optional MP4, and reading run folders for plots.

A run folder written by [`train`][torchrl_delay.training.train] holds ``config.json`` (the
resolved config), ``policy.pt`` (the acting policy's weights), ``evaluations.json`` (the
evaluation curve) and ``summary.json`` (written last, when the run finished).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from torchrl_delay._torchrl import render
from torchrl_delay.checks import WriteError
from torchrl_delay.training.builders import make_env, make_learner
from torchrl_delay.training.config import load_record, validate
from torchrl_delay.training.loop import evaluate
from torchrl_delay.training.records import (
    RecordError,
    code_record,
    config_differences,
    read_json,
    read_torch,
)

__all__ = ["evaluate_saved_policy", "load_policy", "read_runs"]


def load_policy(run_dir: Path, render: bool = False):
    """(config, env, policy) of a finished run; the env has the run's delay process.

    The policy file must belong to the folder: its config is compared with ``config.json``
    (where there is one) and a policy trained on something else is refused, naming the keys.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordError(f"run_dir: {run_dir}: no such folder")
    saved = read_torch(run_dir / "policy.pt", "policy file", "train the run again (its "
                       "checkpoint, if kept, is not a policy file) or restore it from a copy")
    if not isinstance(saved, dict) or "config" not in saved:
        raise RecordError(f"{run_dir / 'policy.pt'}: not a policy file of this library (no "
                          "config inside)")
    if (run_dir / "config.json").exists():
        recorded = read_json(run_dir / "config.json")
        differences = [d for d in config_differences(recorded, saved["config"])
                       if d[0] != "device"]
        if differences:
            listed = "; ".join(f"{k}: {old!r} in config.json, {new!r} in policy.pt"
                               for k, old, new in differences)
            raise RecordError(f"{run_dir / 'policy.pt'}: trained on another config than the "
                              f"folder's ({listed}); it was copied from another run")
        _warn_changed_plugin(run_dir, recorded)
    cfg = load_record(saved["config"])  # evaluated on the CPU, wherever it trained
    cfg["device"] = "cpu"
    train = validate(cfg)
    env = make_env(train, train.seed, render_mode="rgb_array" if render else None)
    learner = make_learner(train, env)
    if learner is None:
        raise RecordError(f"{run_dir / 'policy.pt'}: algo {train.algo.name!r} has no learner "
                          "(a random policy) and so no policy to load")
    if "policy" in saved:
        learner.policy.load_state_dict(saved["policy"])
    else:  # written before the policy was saved whole: the actor alone
        learner.actor.load_state_dict(saved["actor"])
    return cfg, env, learner.policy


def _warn_changed_plugin(run_dir: Path, recorded: dict) -> None:
    """Says so on stderr when an agent's plug-in file differs from the one the run last
    trained with (its SHA-256 in ``code_history``): the policy is rebuilt by today's file."""
    import sys

    history = recorded.get("code_history") or []
    trained = (history[-1].get("plugin") or {}) if history else {}
    plugin = (recorded.get("algo") or {}).get("plugin")
    if not plugin or not trained.get("sha256"):
        return
    now = code_record(recorded).get("plugin") or {}
    if now.get("sha256") != trained["sha256"]:
        print(f"{run_dir}: warning: algo.plugin {plugin} differs from the file the run trained "
              f"with (sha256 {trained['sha256'][:12]} -> {str(now.get('sha256'))[:12]}); the "
              "policy is built by the file as it is now", file=sys.stderr)


def evaluate_saved_policy(
    run_dir: Path, episodes: int = 5, seed: int = 12345, video: Path | None = None,
    fps: int = 30,
) -> list[float]:
    """Deterministic returns of ``episodes`` episodes; ``video`` writes the first as MP4.

    Rendering needs MuJoCo's EGL (GPU or Mesa) or OSMesa; set ``MUJOCO_GL`` accordingly
    (``egl`` is the default here when no display is set).
    """
    if episodes <= 0:
        raise ValueError(f"episodes: got {episodes}; allowed: an integer >= 1")
    if video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        _check_video_path(Path(video))
    cfg, env, policy = load_policy(run_dir, render=video is not None)
    frames: list = []

    def record(episode: int, env) -> None:
        if episode == 0:
            frames.append(render(env))

    returns = evaluate(env, policy, episodes, seed,
                       validate(cfg).env.max_episode_steps,
                       on_step=None if video is None else record)
    if video is not None:
        import imageio.v2 as imageio

        try:
            imageio.mimwrite(str(video), frames, fps=fps, macro_block_size=1)
        except OSError as error:  # the encoder's pipe closed: the file could not be written
            raise WriteError(f"video: cannot write {video} ({error.strerror or error}); "
                             "the returns were measured: choose a writable path") from None
    return returns


def _check_video_path(video: Path) -> None:
    """Creates the video's folder and opens the file for writing now, so that a path that
    cannot be written is found before the episodes run, not after."""
    if video.is_dir():
        raise WriteError(f"video: {video} is a folder; allowed: a file path ending in .mp4")
    existed = video.exists()
    try:
        video.parent.mkdir(parents=True, exist_ok=True)
        video.open("ab").close()
    except OSError as error:
        raise WriteError(f"video: cannot write {video} ({error.strerror}); choose a "
                         "writable path") from None
    if not existed:
        video.unlink()


def read_runs(run_dirs: Iterable[Path]) -> list[dict[str, Any]]:
    """The finished runs among ``run_dirs`` (searched recursively for ``summary.json``).

    A run without ``summary.json`` is unfinished and left out, so a half-done run never
    enters a plot or a table.
    """
    runs = []
    for root in run_dirs:
        for summary_path in sorted(Path(root).rglob("summary.json")):
            summary = read_json(summary_path)
            if summary.get("finished"):
                runs.append({**summary, "run_dir": str(summary_path.parent)})
    return runs
