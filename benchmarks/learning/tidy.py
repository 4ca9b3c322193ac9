"""The learning benchmark's results as tidy tables: one row per run, one per evaluation.

Every table and figure of the report is computed from these two pandas frames, built from
the committed result files (``store.py``) alone:

* ``runs``: one row per finished run: ``suite``, ``file``, ``experiment``, ``agent`` (the
  algo's name, and the variant where an experiment names one), ``env``, ``delay`` (the delay
  config's name), ``max_delay``, ``seed``, ``total_frames``, ``final`` (the mean return of the
  last evaluation), ``final_window`` (the mean of the evaluation returns over the last
  :data:`FINAL_WINDOW` of training, :func:`final_window_return`), ``auc`` (the curve's time
  average), ``early`` (the mean of the evaluations at 20k..40k steps), ``episode_length``
  (the training steps per training episode), ``choices`` (its learner choices,
  :func:`learner_choices`), ``versions``, the machine's ``cpu``, the run's speed (``rate``,
  ``store.run_rate``) and its counters (``wall_clock_s``, ``written``, ``late_states``,
  ``frozen_steps``, ...).
* ``evaluations``: one row per (run, evaluation): the run's keys, ``frames`` and ``return``.

A result file that cannot be trusted is not averaged in; :func:`load` returns it as a
*problem* (which file, what is wrong): evaluations missing from its grid, or a seed that
several files of one cell hold (all of them are left out: none can be told to be the right
one); a cell whose runs recorded different package versions, and a run whose training went
on under other code or versions part of the way (its ``code_history``; for a commit's
change, whether the training code differs between the two), are kept and named.
"""

from __future__ import annotations

import functools
import subprocess
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from store import REPO, agent_name, load_results, run_rate

from torchrl_delay.training.config import load_record
from torchrl_delay.training.records import (  # VERSIONED: the packages a run records
    VERSIONED,
    code_changes,
)

#: the learner choices that tell the paper's Table 4 apart from BPQL's code's (the
#: library's defaults): configs/learner/*.yaml
CHOICES = ("init", "alpha_init", "temperature_loss", "update_order", "fixed_alpha")

#: the early-return window (steps, both ends included): where BPQL's curve rises after its
#: 10k steps of random actions
EARLY = (20_000, 40_000)
#: the windowed final return's share of training: the evaluations at frames above
#: (1 - FINAL_WINDOW) x total_frames, and at least the last one
FINAL_WINDOW = Fraction(1, 10)
#: the keys that name a cell: its runs differ in their seed only
CELL = ["suite", "agent", "env", "delay", "total_frames"]

__all__ = ["CELL", "CHOICES", "EARLY", "FINAL_WINDOW", "KINDS", "Problem", "anchor_frames",
           "area_under_curve", "code_spread", "early_return", "evaluation_frame",
           "final_window_return", "learner_choices", "load", "run_rows"]


#: the kinds of :class:`Problem`: a file left out, and the flags of a file that is kept
LEFT_OUT = "left out of the tables"
CODE_CHANGED = "trained on other code part of the way"
FIRST_STRETCH_UNKNOWN = "the code of its first stretch is not recorded"
VERSIONS_MISSING = "no package versions recorded"
MIXED_VERSIONS = "a cell of runs on different package versions"
KINDS = (LEFT_OUT, CODE_CHANGED, FIRST_STRETCH_UNKNOWN, VERSIONS_MISSING, MIXED_VERSIONS)


@dataclass(frozen=True)
class Problem:
    """A result file left out of (or flagged in) the tables, and why (``kind``, one of
    :data:`KINDS`)."""

    file: str
    what: str
    kind: str = LEFT_OUT


def area_under_curve(frames: Sequence[float], values: Sequence[float],
                     until: float | None = None) -> float:
    """The time average of an evaluation curve over its evaluated frames (trapezoid rule),
    up to ``until`` frames where given: in return units, comparable to a return."""
    frames, values = np.asarray(frames, float), np.asarray(values, float)
    keep = frames <= until if until is not None else np.ones_like(frames, bool)
    frames, values = frames[keep], values[keep]
    if frames.size == 0:
        raise ValueError("frames: no evaluation in range; a curve needs one")
    if frames.size == 1:
        return float(values[0])
    return float(np.trapezoid(values, frames) / (frames[-1] - frames[0]))


def early_return(frames: Sequence[float], values: Sequence[float],
                 window: tuple[int, int] = EARLY) -> float:
    """The mean of the evaluations within ``window`` (inclusive); NaN where none lies there."""
    frames, values = np.asarray(frames, float), np.asarray(values, float)
    inside = (frames >= window[0]) & (frames <= window[1])
    return float(values[inside].mean()) if inside.any() else float("nan")


def final_window_return(frames: Sequence[float], values: Sequence[float], total_frames: int,
                        window: Fraction = FINAL_WINDOW) -> float:
    """The mean of the evaluations over the last ``window`` of ``total_frames`` (those at
    frames above (1 - window) x total_frames), or of the last evaluation where none is
    there; NaN for no evaluation."""
    frames, values = np.asarray(frames, float), np.asarray(values, float)
    if frames.size == 0:
        return float("nan")
    inside = frames > float((1 - window) * total_frames)
    return float(values[inside].mean()) if inside.any() else float(values[-1])


def _versions(summary: dict[str, Any]) -> str:
    environment = summary.get("environment")
    if environment is None:
        return "not recorded"
    versions = environment["versions"]
    return ", ".join(f"{name} {versions[name].split('+')[0]}" for name in VERSIONED
                     if name in versions)


#: What a run trains: the package, the recipes and the Hydra configs, less the sweep's suite
#: files (``configs/benchmark``: which runs to launch, in what order), as git pathspecs.
TRAINING_CODE = ("torchrl_delay", "recipes", "configs", ":(exclude)configs/benchmark")


@functools.cache
def training_code_diff(old: str, new: str, repo: Path = REPO) -> tuple[str, ...] | None:
    """The files of :data:`TRAINING_CODE` that differ between two commits; None where this
    clone cannot tell (no git, or a commit not in its history)."""
    try:
        diff = subprocess.run(["git", "diff", "--name-only", old, new, "--", *TRAINING_CODE],
                              cwd=repo, capture_output=True, text=True, check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):  # as records.git_commit's git calls
        return None
    return tuple(diff.stdout.split())


def code_spread(commits: Iterable[str], repo: Path = REPO) -> dict[str, Any]:
    """What a set of runs trained on: its distinct ``commits`` (a ``-dirty`` one counts as its
    commit) and the :data:`TRAINING_CODE` files that differ between the first and any other
    (``files``; None where this clone cannot tell)."""
    distinct = sorted({str(c).removesuffix("-dirty") for c in commits if c})
    differing: set[str] = set()
    for other in distinct[1:]:
        files = training_code_diff(distinct[0], other, repo)
        if files is None:
            return {"commits": len(distinct), "files": None}
        differing.update(files)
    return {"commits": len(distinct), "files": len(differing)}


def _training_code_verdict(old: str, new: str, repo: Path = REPO) -> str:
    files = training_code_diff(old, new, repo)
    if files is None:
        return "whether the training code differs, this clone cannot tell"
    if not files:
        return "the training code (torchrl_delay/, recipes/, configs/ less its suite files) " \
               "is the same at both"
    return f"the training code differs in {len(files)} file(s): {', '.join(files[:4])}" \
           f"{' ...' if len(files) > 4 else ''}"


def _code_changes(history: list[dict[str, Any]], repo: Path = REPO) -> list[str]:
    """Where a run's training went on under other code or package versions than before
    (its ``code_history``; a change of CPU or Python alone is not counted), and, for a
    change of commit, whether the training code itself differs (:func:`training_code_diff`)."""
    found = []
    for before, now in pairwise(history):
        changes = code_changes(before, now, ignore=("cpu", "python"))
        if before.get("git_commit") != now.get("git_commit"):
            changes.append(_training_code_verdict(str(before.get("git_commit")),
                                                  str(now.get("git_commit")), repo))
        if changes:
            found.append(f"from {now['from_frames']} frames: {'; '.join(changes)}")
    return found


def _first_stretch(history: list[dict[str, Any]], queue: dict[str, Any] | None) -> str:
    """``known`` where the commit a run's training began on is recorded (its code history
    starts at 0 frames, or the sweep that finished it launched it at 0 frames), else what
    is not known."""
    if history and history[0].get("from_frames") == 0:
        return "known"
    started = (queue or {}).get("started_at_frames")
    if started == 0:
        return "known"
    if started is None and not history:
        return "no code history and no sweep queue: whether it was resumed cannot be told"
    return "resumed with no code history of its first stretch: the commit it trained on " \
           "first is unknown"


def learner_choices(config: dict[str, Any]) -> str | None:
    """A run's :data:`CHOICES` as ``key=value`` words (a config saved before a key existed
    holds the value of its time); None for the random policy, which learns nothing."""
    if config["algo"].get("loss") == "none":
        return None
    config = load_record(config)
    return " ".join(f"{key}={config.get(key)}" for key in CHOICES)


def run_rows(record: dict[str, Any], suite: str, file: str) -> tuple[dict, list[dict]]:
    """A result record's run row and its evaluation rows."""
    config, summary = record["config"], record["summary"]
    evaluations = summary["evaluations"]
    frames = [e["frames"] for e in evaluations]
    values = [e["mean"] for e in evaluations]
    replay = summary.get("replay") or {}
    history = summary.get("code_history") or []
    run = {
        "suite": suite, "file": file, "experiment": record.get("experiment"),
        "agent": agent_name(config["algo"]["name"], config.get("variant")),
        "algo": config["algo"]["name"],
        "loss": config["algo"].get("learner", "sac"), "env": config["env"]["id"],
        "delay": config["delay"]["name"], "max_delay": summary.get("max_delay"),
        "seed": int(summary["seed"]), "total_frames": int(config["total_frames"]),
        "frames": int(summary["frames"]),
        "final": float(values[-1]) if values else float("nan"),
        "final_window": final_window_return(frames, values, int(config["total_frames"])),
        "auc": area_under_curve(frames, values) if values else float("nan"),
        "early": early_return(frames, values),
        "wall_clock_s": float(summary["wall_clock_s"]),
        "rate": run_rate(summary),
        "choices": learner_choices(config),
        "written": (1 - replay["excluded"] / summary["frames"]) if replay else float("nan"),
        "late_states": summary.get("late_states", 0),
        "frozen_steps": summary.get("frozen_steps", 0),
        "episode_length": summary["frames"] / summary["episodes"]
                          if summary.get("episodes") else float("nan"),
        "arrivals_simulated": bool(summary.get("arrivals_simulated", False)),
        "process_seeds": len(summary.get("process_seeds") or [0]),
        "versions": _versions(summary),
        "cpu": (summary.get("environment") or {}).get("cpu")
               or record.get("machine", {}).get("cpu_model"),
        "commit": (config.get("git_commit") or "")[:7],
        # every stretch's commit where the run recorded them, else the last stretch's
        "commits": tuple(h.get("git_commit") for h in history) if history
                   else (config.get("git_commit"),),
        # whether the commit of the run's first stretch is known: it recorded each stretch,
        # or the sweep launched it from zero frames
        "first_stretch": _first_stretch(history, record.get("queue")),
        "queue": record.get("queue"),
        "returns": tuple(tuple(e["returns"]) for e in evaluations),
        "code_changes": _code_changes(history),
        "expected_evaluations": list(range(config["eval_every"], config["total_frames"] + 1,
                                           config["eval_every"])),
        "evaluated": frames,
    }
    rows = [{**{k: run[k] for k in (*CELL, "seed", "file", "versions")},
             "frames": f, "return": v} for f, v in zip(frames, values, strict=True)]
    return run, rows


def anchor_frames(anchor: dict[str, Any], file: str,
                  total_frames: int | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs, evaluations) of an anchors file: evaluation curves of another code base, one
    per seed, ``{"runs": [{"seed", "evaluations": [{"frames", "mean"}]}]}``. A run stopped
    part of the way (its last evaluation before ``total_frames``) has an ``early`` return
    only where it reached the end of :data:`EARLY`, and a ``final_window`` only where it
    reached ``total_frames`` (NaN otherwise); ``reached`` is its last evaluation's frames."""
    runs, rows = [], []
    for run in anchor["runs"]:
        frames = [e["frames"] for e in run["evaluations"]]
        values = [e["mean"] for e in run["evaluations"]]
        name = f"{file}#seed{run['seed']}"
        reached = frames[-1] if frames else 0
        complete = total_frames is None or reached >= total_frames
        runs.append({"file": name, "seed": int(run["seed"]), "reached": reached,
                     "final": float(values[-1]) if complete else float("nan"),
                     "final_window": final_window_return(frames, values, total_frames)
                     if total_frames is not None and complete else float("nan"),
                     "early": early_return(frames, values) if reached >= EARLY[1]
                     else float("nan")})
        rows += [{"file": name, "frames": f, "return": v} for f, v in zip(frames, values,
                                                                           strict=True)]
    return pd.DataFrame(runs), pd.DataFrame(rows)


def _check(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[Problem]]:
    """The runs that can be averaged, and a problem for each that cannot or is flagged."""
    problems: list[Problem] = []
    incomplete = runs.apply(lambda r: r["evaluated"] != r["expected_evaluations"], axis=1)
    for _, run in runs[incomplete].iterrows():
        missing = sorted(set(run["expected_evaluations"]) - set(run["evaluated"]))
        problems.append(Problem(run["file"], f"evaluations missing at {missing[:4]} frames"
                                f"{' ...' if len(missing) > 4 else ''} (has "
                                f"{len(run['evaluated'])} of "
                                f"{len(run['expected_evaluations'])}): left out"))
    runs = runs[~incomplete]
    duplicated = runs.duplicated([*CELL, "seed"], keep=False)  # which one is right? neither
    for _, twins in runs[duplicated].groupby([*CELL, "seed"]):
        problems.append(Problem(", ".join(twins["file"]), f"seed {twins['seed'].iloc[0]} "
                                f"again, {len(twins)} files for one run: all left out"))
    runs = runs[~duplicated]
    for _, run in runs[runs["code_changes"].map(bool)].iterrows():
        problems.append(Problem(run["file"], "trained on other code part of the way ("
                                f"{', '.join(run['code_changes'])}): kept", CODE_CHANGED))
    for _, run in runs[runs["first_stretch"] != "known"].iterrows():
        problems.append(Problem(run["file"], f"{run['first_stretch']} (the commit its record "
                                "names is its last stretch's): kept", FIRST_STRETCH_UNKNOWN))
    for _, run in runs[runs["versions"] == "not recorded"].iterrows():
        problems.append(Problem(run["file"], "records no package versions (no `environment` "
                                "in its summary): kept", VERSIONS_MISSING))
    recorded = runs[runs["versions"] != "not recorded"]
    for key, cell in recorded.groupby(CELL):
        if cell["versions"].nunique() > 1:
            for versions, files in cell.groupby("versions")["file"]:
                problems.append(Problem(", ".join(files), f"cell {'/'.join(map(str, key))} "
                                        f"mixes versions; these ran on {versions}",
                                        MIXED_VERSIONS))
    return runs.reset_index(drop=True), problems


def load(roots: dict[str, Path]) -> tuple[pd.DataFrame, pd.DataFrame, list[Problem]]:
    """(runs, evaluations, problems) of the result files under each suite's root."""
    run_list, evaluation_list = [], []
    for suite, root in roots.items():
        for path, record in load_results(root, with_paths=True):
            shown = path.relative_to(REPO) if path.is_relative_to(REPO) else path
            run, rows = run_rows(record, suite, str(shown))
            run_list.append(run)
            evaluation_list.extend(rows)
    runs = pd.DataFrame(run_list, columns=None if run_list else [*CELL, "seed", "file"])
    if runs.empty:
        return runs, pd.DataFrame(columns=[*CELL, "seed", "frames", "return"]), []
    runs, problems = _check(runs)
    evaluations = evaluation_frame(evaluation_list, runs["file"])
    return runs, evaluations, problems


def evaluation_frame(rows: Iterable[dict], files: Iterable[str]) -> pd.DataFrame:
    """The evaluation rows of the kept runs' files."""
    frame = pd.DataFrame(list(rows))
    return frame[frame["file"].isin(set(files))].reset_index(drop=True)
