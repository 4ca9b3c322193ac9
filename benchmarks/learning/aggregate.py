"""Statistics of the learning benchmark, computed from result files alone.

A *cell* is every finished run of one (env id, algorithm, delay config name, total
frames): its seeds. Per run: the final evaluation return (the mean over the evaluation
episodes at the last evaluation) and the area under the evaluation curve, reported as the
curve's time average, (1 / (T - t_1)) ∫ J(t) dt by the trapezoid rule over the evaluation
points t_1 < ... < T, so it is in return units and comparable to the final return. Per
cell: mean and sample standard deviation (ddof = 1) over seeds, and the paper's delay-free
normalized score (Section 4.4, eq. 23), (J - J_random) / (J_delay-free - J_random), from
the cell means of the final returns.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Cell", "area_under_curve", "cells_of", "evaluation_returns", "identical_curves",
           "normalized_score"]


def area_under_curve(evaluations: Sequence[dict[str, Any]]) -> float:
    """The time average of the mean evaluation return over the evaluated frames."""
    if not evaluations:
        raise ValueError("evaluations: empty; a run without evaluations has no curve")
    if len(evaluations) == 1:
        return float(evaluations[0]["mean"])
    frames = [e["frames"] for e in evaluations]
    values = [e["mean"] for e in evaluations]
    area = sum((f1 - f0) * (v0 + v1) / 2
               for f0, f1, v0, v1 in zip(frames, frames[1:], values, values[1:], strict=False))
    return area / (frames[-1] - frames[0])


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    mean = statistics.fmean(values)
    return mean, (statistics.stdev(values) if len(values) > 1 else 0.0)


@dataclass
class Cell:
    """The finished runs of one (env id, algo, delay name, total frames)."""

    env: str
    algo: str
    delay: str
    frames: int
    runs: list[dict[str, Any]] = field(default_factory=list)  # result records

    @property
    def seeds(self) -> list[int]:
        return sorted(r["summary"]["seed"] for r in self.runs)

    def finals(self) -> list[float]:
        return [r["summary"]["final_eval_return"] for r in self.runs]

    def aucs(self) -> list[float]:
        return [area_under_curve(r["summary"]["evaluations"]) for r in self.runs]

    def final(self) -> tuple[float, float]:
        return _mean_std(self.finals())

    def auc(self) -> tuple[float, float]:
        return _mean_std(self.aucs())

    def by_seed(self) -> dict[int, dict[str, Any]]:
        """The cell's result records by seed."""
        return {r["summary"]["seed"]: r for r in self.runs}

    def curve(self) -> tuple[list[int], list[float], list[float]]:
        """Evaluation frames and the mean and std over seeds of the evaluation return."""
        by_frames: dict[int, list[float]] = {}
        for run in self.runs:
            for e in run["summary"]["evaluations"]:
                by_frames.setdefault(e["frames"], []).append(e["mean"])
        frames = sorted(f for f, v in by_frames.items() if len(v) == len(self.runs))
        stats = [_mean_std(by_frames[f]) for f in frames]
        return frames, [m for m, _ in stats], [s for _, s in stats]


def cells_of(records: Iterable[dict[str, Any]]) -> dict[tuple[str, str, str, int], Cell]:
    """Groups result records by (env id, algo, delay name, total frames)."""
    cells: dict[tuple[str, str, str, int], Cell] = {}
    for record in records:
        config = record["config"]
        key = (config["env"]["id"], config["algo"]["name"], config["delay"]["name"],
               int(config["total_frames"]))
        cells.setdefault(key, Cell(*key)).runs.append(record)
    return cells


def normalized_score(value: float, delay_free: float, random: float) -> float:
    """The paper's delay-free normalized score (Section 4.4)."""
    if delay_free == random:
        raise ValueError("delay_free equals random: the normalized score is undefined")
    return (value - random) / (delay_free - random)


def identical_curves(a: Cell, b: Cell) -> tuple[int, int]:
    """How many seeds the two cells share, and in how many their evaluation returns
    (every episode of every evaluation) are exactly equal."""
    runs_a = {r["summary"]["seed"]: r for r in a.runs}
    runs_b = {r["summary"]["seed"]: r for r in b.runs}
    shared = sorted(set(runs_a) & set(runs_b))
    same = sum(evaluation_returns(runs_a[s]) == evaluation_returns(runs_b[s]) for s in shared)
    return len(shared), same


def evaluation_returns(run: dict[str, Any]) -> list[list[float]]:
    """Every episode return of every evaluation of a result record."""
    return [e["returns"] for e in run["summary"]["evaluations"]]
