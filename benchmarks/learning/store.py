"""Where the learning benchmark keeps things, and how a finished run becomes a result file.

A *run folder* (``runs_root/<algo>/<env>/<delay>/seed<k>``, not committed) is what the train
recipe writes: ``config.json``, ``summary.json``, ``checkpoint.pt``... A *result file*
(``benchmarks/results/learning/<suite>/runs/<algo>/<env>/<delay>/seed<k>.json``, committed)
holds a finished run's resolved config (seed and git commit included), its summary and
evaluations, and the machine it ran on. Tables and plots are computed from result files
alone; a run becomes one only when its ``summary.json`` says ``finished``, so a half-finished
run never reaches a table.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
from itertools import pairwise
from pathlib import Path
from typing import Any

import torch

from torchrl_delay.training.records import cpu_model

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results" / "learning"

__all__ = ["REPO", "RESULTS", "export_run", "finished_summary", "load_results", "result_path",
           "run_rate"]


def agent_name(algo: str, variant: str | None) -> str:
    """A run's agent as the report names its cell: the algo's name, ``:variant`` where the
    run is a named variant of it."""
    return algo if variant is None else f"{algo}:{variant}"


def result_path(results_root: Path, runs_root: Path, run_dir: Path) -> Path:
    """The result file of a run folder: the same relative path, as ``.json``."""
    relative = Path(run_dir).resolve().relative_to(Path(runs_root).resolve())
    return Path(results_root) / "runs" / relative.with_suffix(".json")


def finished_summary(run_dir: Path) -> dict[str, Any] | None:
    """The run's summary if it finished, else None (running, killed, or never started)."""
    path = Path(run_dir) / "summary.json"
    if not path.exists():
        return None
    summary = json.loads(path.read_text())
    return summary if summary.get("finished") else None


def _machine() -> dict[str, Any]:
    """What the run was exported on (the run's own summary records its CPU and versions)."""
    return {"processor": platform.processor() or platform.machine(), "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "torch": torch.__version__}


def export_run(run_dir: Path, destination: Path, experiment: str,
               queue: dict[str, Any] | None = None) -> dict[str, Any]:
    """Writes the result file of a finished run (atomically); returns what it wrote.

    ``queue``: what the sweep that finished the run knows of it (``job``, its name;
    ``started_at_frames``, the frames behind it when that sweep launched it; ``beside``, the
    jobs that ran next to it, None where not known), stored as the record's ``queue`` entry
    so wall-clock times can be read fairly.
    """
    summary = finished_summary(run_dir)
    if summary is None:
        raise ValueError(f"run_dir: {run_dir} has not finished (no finished summary.json)")
    config = json.loads((Path(run_dir) / "config.json").read_text())
    record = {"experiment": experiment, "config": config, "summary": summary,
              "machine": _machine()}
    if queue is not None:
        record["queue"] = queue
    destination.parent.mkdir(parents=True, exist_ok=True)
    tmp = destination.with_name(destination.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, destination)
    return record


def load_results(results_root: Path, with_paths: bool = False) -> list:
    """Every result file under ``results_root/runs`` (finished runs only, by construction);
    with ``with_paths``, as (path, record) pairs."""
    paths = sorted((Path(results_root) / "runs").rglob("*.json"))
    records = [json.loads(path.read_text()) for path in paths]
    return list(zip(paths, records, strict=True)) if with_paths else records


def run_rate(summary: dict[str, Any]) -> float | None:
    """A finished run's steps/s: the median over its stretches between evaluations (each
    evaluation records the run's wall clock so far), so that a stretch spent paused or
    beside other work does not set the speed; the whole run's frames over its wall clock
    where its evaluations hold no wall clock. None without a wall clock."""
    points = [(0, 0.0)] + [(e["frames"], e["wall_clock"]) for e in summary["evaluations"]
                           if e.get("wall_clock") is not None]
    stretches = [(f1 - f0) / (w1 - w0) for (f0, w0), (f1, w1) in pairwise(points)
                 if w1 > w0 and f1 > f0]
    if len(points) == len(summary["evaluations"]) + 1 and stretches:
        return statistics.median(stretches)
    return summary["frames"] / summary["wall_clock_s"] if summary["wall_clock_s"] > 0 else None
