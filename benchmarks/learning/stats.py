"""The report's statistics: those of Agarwal et al. (NeurIPS 2021), computed by ``rliable``.

* a cell's **IQM** (the interquartile mean over its runs, the 25 % trimmed mean) and its
  **mean**, each with a 95 % stratified-bootstrap confidence interval (percentile method);
* the **probability of improvement** P(X > Y), the probability that a run of X scores above
  a run of Y (the Mann-Whitney U statistic over both sets of runs, ties counting one half),
  with its 95 % CI from resampling the runs of X and of Y independently;
* **performance profiles**: the fraction of runs (over tasks) whose normalized score
  exceeds τ, with bootstrap CIs.

The report's one rule: X is better than Y when the 95 % CI of P(X > Y) lies above 0.5, worse
when it lies below, and the two are not told apart when it holds 0.5; with fewer than
:data:`MIN_RUNS` runs on either side there is no verdict.

rliable's bootstrap draws from NumPy's global generator; each function here seeds it first
(:data:`SEED`), so the report is the same number for number on every run.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.stats
from rliable import library, metrics

#: bootstrap replications per interval, and per point of a learning curve's band
REPS = 2000
CURVE_REPS = 500
CONFIDENCE = 0.95
SEED = 0

__all__ = ["BETTER", "MIN_RUNS", "NOT_TOLD_APART", "TOO_FEW_RUNS", "WORSE", "curve",
           "improvement", "interval", "probability_of_improvement", "profile", "verdict"]

BETTER, WORSE, NOT_TOLD_APART = "better", "worse", "not told apart"
TOO_FEW_RUNS = "too few runs"
#: runs each side needs before a comparison gets a verdict: with fewer, every bootstrap
#: resample holds one or two values, and the interval says nothing
MIN_RUNS = 3


def _matrix(scores: Sequence[float] | np.ndarray) -> np.ndarray:
    """Scores as rliable's (runs, tasks) matrix: one column for a single task."""
    array = np.asarray(scores, dtype=float)
    return array[:, None] if array.ndim == 1 else array


def _intervals(data: Mapping[str, np.ndarray | tuple], func: Callable,
               reps: int | None = None) -> tuple[dict, dict]:
    np.random.seed(SEED)
    return library.get_interval_estimates(dict(data), func, reps=reps or REPS,
                                          confidence_interval_size=CONFIDENCE)


def _cached(function: Callable) -> Callable:
    """``function`` of score arrays, computed once per distinct scores: the report asks for
    the same cell (a reference, a re-measured cell) in several sections."""
    cache: dict = {}

    def cached(*arrays):
        key = tuple((np.shape(a), tuple(np.ravel(np.asarray(a, float)))) for a in arrays)
        if key not in cache:
            cache[key] = function(*arrays)
        return copy.deepcopy(cache[key])

    cached.__doc__, cached.__name__ = function.__doc__, function.__name__
    return cached


@_cached
def interval(scores: Sequence[float] | np.ndarray) -> dict | None:
    """IQM and mean of a cell's runs (or of a (runs, tasks) matrix) with their 95 % CIs;
    None for no runs. One run has a point CI."""
    matrix = _matrix(scores)
    if matrix.shape[0] == 0:
        return None
    points, cis = _intervals({"cell": matrix}, lambda x: np.array(
        [metrics.aggregate_iqm(x), metrics.aggregate_mean(x)]))
    (iqm, mean), ci = points["cell"], cis["cell"]
    return {"n": int(matrix.shape[0]), "iqm": float(iqm), "iqm_ci": [*map(float, ci[:, 0])],
            "mean": float(mean), "mean_ci": [*map(float, ci[:, 1])]}


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """``rliable.metrics.probability_of_improvement`` without its per-task Mann-Whitney
    call: the mean over tasks of P(x > y) + P(x = y) / 2 over all pairs of runs (the U
    statistic over the pairs), in one array operation, so that a bootstrap of thousands of
    replications takes milliseconds rather than seconds. The tests hold it equal to
    rliable's."""
    above = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(above + ties / 2))


def verdict(ci: Sequence[float], runs: Sequence[int] = (MIN_RUNS, MIN_RUNS)) -> str:
    """The report's rule on the 95 % CI of P(X > Y), given ``runs`` on each side."""
    if min(runs) < MIN_RUNS:
        return TOO_FEW_RUNS
    return BETTER if ci[0] > 0.5 else WORSE if ci[1] < 0.5 else NOT_TOLD_APART


@_cached
def improvement(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> dict | None:
    """P(X > Y) with its 95 % CI and the verdict; None where either side has no run."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[0] == 0 or y.shape[0] == 0:
        return None
    points, cis = _intervals({"pair": (x, y)}, probability_of_improvement)
    ci, runs = [float(v) for v in np.ravel(cis["pair"])], [int(x.shape[0]), int(y.shape[0])]
    return {"p": float(points["pair"]), "ci": ci, "n": runs, "verdict": verdict(ci, runs)}


def curve(values: np.ndarray) -> dict:
    """Per evaluation (the columns of a (runs, evaluations) matrix): the IQM over runs and
    its 95 % CI band (:data:`CURVE_REPS` replications)."""
    values = _matrix(values)
    points, cis = _intervals({"curve": values},
                             lambda x: scipy.stats.trim_mean(x, 0.25, axis=0), CURVE_REPS)
    return {"iqm": points["curve"].tolist(), "low": cis["curve"][0].tolist(),
            "high": cis["curve"][1].tolist()}


def profile(scores: Mapping[str, np.ndarray], taus: np.ndarray) -> tuple[dict, dict]:
    """Performance profiles: per agent, the fraction of its (runs x tasks) scores above each
    τ, and the 95 % CIs (:data:`CURVE_REPS` replications; each agent's matrix must hold as
    many runs for every task)."""
    np.random.seed(SEED)
    return library.create_performance_profile(dict(scores), taus, reps=CURVE_REPS,
                                              confidence_interval_size=CONFIDENCE)
