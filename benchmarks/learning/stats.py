"""The report's statistics: those of Agarwal et al. (NeurIPS 2021), computed by ``rliable``.

* a cell's **IQM** (the interquartile mean over its runs, the 25 % trimmed mean) and its
  **mean**, each with a 95 % stratified-bootstrap confidence interval (percentile method);
* the **probability of improvement** P(X > Y), the probability that a run of X scores above
  a run of Y (the Mann-Whitney U statistic over both sets of runs, ties counting one half),
  with its 95 % CI from resampling the runs of X and of Y independently;
* **performance profiles**: the fraction of runs (over tasks) whose normalized score
  exceeds τ, with bootstrap CIs.

The report's one decision rule, with a stated error rate:

* per comparison, an **exact two-sided permutation test** of the two sets of runs' scores
  (:func:`exact_p_value`): the statistic is the Mann-Whitney U (ties counting one half, so
  U / (n m) is the P(X > Y) above), and the p-value is the fraction of all C(n + m, n) ways
  of splitting the pooled runs into n and m whose U lies at least as far from n m / 2 as the
  observed one. Under the null that the two agents' runs are exchangeable, P(p <= α) <= α;
* over a **family** of comparisons, **Holm's step-down correction** (:func:`holm`), so that
  under that null for every comparison of the family, the chance of any verdict in the
  family is at most :data:`ALPHA` (the family-wise error rate);
* X is **better** than Y where the Holm-adjusted p-value is at most :data:`ALPHA` and
  P(X > Y) > 0.5, **worse** where it is at most :data:`ALPHA` and P(X > Y) < 0.5, and **not
  decided at n vs m runs** otherwise (:func:`decide`). Few runs bound the p-value from
  below (:func:`smallest_p_value`: 2 / C(n + m, n)), so at 3 vs 3 runs (0.1) nothing can be
  decided.

IQM, its CI, and P(X > Y) with its CI are the effect sizes reported beside the verdict.

rliable's bootstrap draws from NumPy's global generator; each function here seeds it first
(:data:`SEED`), so the report is the same number for number on every run.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.stats
from rliable import library, metrics

#: bootstrap replications per interval, and per point of a learning curve's band
REPS = 2000
CURVE_REPS = 500
CONFIDENCE = 0.95
SEED = 0

#: the family-wise error rate each family of comparisons is held to
ALPHA = 0.05

__all__ = ["ALPHA", "BETTER", "WORSE", "curve", "decide", "exact_p_value", "holm",
           "improvement", "interval", "not_decided", "probability_of_improvement", "profile",
           "smallest_p_value"]

BETTER, WORSE = "better", "worse"


def not_decided(runs: Sequence[int]) -> str:
    """The wording of a comparison the rule does not decide, with its run counts."""
    return f"not decided at {runs[0]} vs {runs[1]} runs"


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


@functools.lru_cache(maxsize=256)
def _null_counts(doubled_ranks: tuple[int, ...], n: int) -> np.ndarray:
    """How many of the splits of the pooled runs into n and the rest give each sum of twice
    the midranks to the n (a 0/1 knapsack count over the pooled runs)."""
    total = sum(doubled_ranks)
    counts = np.zeros((n + 1, total + 1))
    counts[0, 0] = 1.0
    for rank in doubled_ranks:
        counts[1:, rank:] = counts[1:, rank:] + counts[:-1, :total + 1 - rank]
    return counts[n]


def exact_p_value(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """The exact two-sided permutation p-value of the Mann-Whitney U of ``x`` against ``y``
    (one task's scores): over all C(n + m, n) splits of the pooled scores into n and m, the
    fraction whose U lies at least as far from n m / 2 as the observed U. Ties take their
    midrank (a tie counts one half in U), and the count runs over the pooled scores with
    their ties, so the test is exact with ties too: it is the permutation test of
    |U - n m / 2|, the distance of P(X > Y) from one half (with ties U's null distribution
    need not be symmetric, and this is not twice a one-sided p-value). Without ties it is
    ``scipy.stats.mannwhitneyu(method="exact")``'s two-sided p-value."""
    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    n, m = x.size, y.size
    if n == 0 or m == 0:
        raise ValueError("exact_p_value: each side needs a run")
    pooled = np.concatenate([x, y])
    # twice each midrank: 2 (scores below) + (scores equal, itself included) + 1
    doubled = 2 * (pooled[:, None] > pooled).sum(1) + (pooled[:, None] == pooled).sum(1) + 1
    counts = _null_counts(tuple(sorted(doubled.tolist())), n)
    # twice U = twice the rank sum of x - n (n + 1); twice its null mean is n m
    gap = np.abs(np.arange(counts.size) - n * (n + 1) - n * m)
    observed = abs(int(doubled[:n].sum()) - n * (n + 1) - n * m)
    return float(min(1.0, counts[gap >= observed].sum() / math.comb(n + m, n)))


def smallest_p_value(n: int, m: int) -> float:
    """The smallest p-value :func:`exact_p_value` can give at n vs m runs: every run of one
    side above every run of the other, 2 of the C(n + m, n) splits."""
    return min(1.0, 2 / math.comb(n + m, n))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given: the k-th smallest p-value
    times (m - k + 1), made non-decreasing in that order and capped at 1. Rejecting where
    the adjusted p-value is at most α holds the family-wise error rate at α."""
    p = np.asarray(p_values, float)
    order = np.argsort(p, kind="stable")
    steps = np.maximum.accumulate((p.size - np.arange(p.size)) * p[order])
    adjusted = np.empty(p.size)
    adjusted[order] = np.minimum(1.0, steps)
    return adjusted.tolist()


def decide(family: Sequence[dict], alpha: float = ALPHA) -> list[dict]:
    """Decides a family of comparisons (:func:`improvement`'s results) by Holm's correction
    of their exact p-values: each gets ``p_holm``, ``family_size`` and its ``verdict``."""
    for found, adjusted in zip(family, holm([f["p_value"] for f in family]), strict=True):
        decided = adjusted <= alpha and found["p"] != 0.5
        found["p_holm"], found["family_size"] = adjusted, len(family)
        found["verdict"] = (BETTER if found["p"] > 0.5 else WORSE) if decided else \
            not_decided(found["n"])
    return list(family)


@_cached
def improvement(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> dict | None:
    """P(X > Y) with its 95 % CI, the runs on each side and the exact test's p-value (one
    task's scores); None where either side has no run. The verdict is its family's
    (:func:`decide`)."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[0] == 0 or y.shape[0] == 0:
        return None
    if x.shape[1] != 1 or y.shape[1] != 1:
        raise ValueError("improvement: one task's scores a side")
    points, cis = _intervals({"pair": (x, y)}, probability_of_improvement)
    ci, runs = [float(v) for v in np.ravel(cis["pair"])], [int(x.shape[0]), int(y.shape[0])]
    return {"p": float(points["pair"]), "ci": ci, "n": runs, "p_value": exact_p_value(x, y)}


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
