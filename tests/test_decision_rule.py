"""The report's decision rule: exact permutation tests, Holm's correction over a family, and
their error rates under the null, measured by simulation at the run counts the report uses."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "learning"))

import stats
from store import REPO

ALPHA = stats.ALPHA
SEED = 20240601
#: simulated comparisons per run count, and simulated families per family
SINGLE, FAMILIES = 4000, 2000
COMMITTED = json.loads((REPO / "BENCHMARKS.json").read_text())
#: every run count the committed report compares at, and 10 vs 10
RUN_COUNTS = sorted({tuple(r["runs"]) for r in COMMITTED["smallest_p"]} | {(10, 10)})
#: the report's families on one run count (runs, size) that a verdict is possible in, and a
#: family of 10 at 10 vs 10
DECIDABLE = sorted({(*f["runs"][0], f["size"]) for f in COMMITTED["families"]
                    if len(f["runs"]) == 1
                    and f["size"] * stats.smallest_p_value(*f["runs"][0]) <= ALPHA}
                   | {(10, 10, 10)})


def margin(draws: int, rate: float = ALPHA) -> float:
    """Three Monte Carlo standard errors of a rate estimated from ``draws`` draws."""
    return 3 * math.sqrt(rate * (1 - rate) / draws)


def null_p_values(n: int, m: int, shape: tuple[int, ...], seed: int) -> np.ndarray:
    """Exact p-values of comparisons of two identical agents: n and m runs drawn i.i.d. from
    one continuous distribution."""
    rng = np.random.default_rng(seed)
    runs = rng.normal(size=(*shape, n + m))
    return np.array([stats.exact_p_value(r[:n], r[n:]) for r in runs.reshape(-1, n + m)]
                    ).reshape(shape)


def holm_rejects_any(p_values: np.ndarray) -> np.ndarray:
    return np.array([min(stats.holm(family)) <= ALPHA for family in p_values])


# --- the exact test -------------------------------------------------------------------------

@pytest.mark.parametrize(("n", "m"), [(5, 5), (10, 5), (3, 3), (3, 1), (1, 1)])
def test_complete_separation_gives_the_smallest_p_value_two_splits_of_all(n, m):
    x, y = np.arange(n) + 100.0, np.arange(m, dtype=float)
    assert stats.exact_p_value(x, y) == pytest.approx(min(1, 2 / math.comb(n + m, n)))
    assert stats.exact_p_value(y, x) == stats.exact_p_value(x, y)
    assert stats.smallest_p_value(n, m) == pytest.approx(min(1, 2 / math.comb(n + m, n)))
    assert stats.smallest_p_value(5, 5) == pytest.approx(2 / 252)  # 0.0079


def test_a_hand_worked_p_value_with_ties():
    # pooled 1, 2, 2, 3: midranks 1, 2.5, 2.5, 4; x = {1, 2} has rank sum 3.5, U = 0.5
    # (P(X > Y) = 0.5 / 4), |U - 2| = 1.5. The 6 splits give U = 0.5, 0.5, 2, 2, 3.5, 3.5:
    # 4 of 6 at least 1.5 from 2
    assert stats.exact_p_value([1.0, 2.0], [2.0, 3.0]) == pytest.approx(4 / 6)
    assert stats.improvement([1.0, 2.0], [2.0, 3.0])["p"] == pytest.approx(0.125)
    assert stats.exact_p_value([4.0, 4.0, 4.0], [4.0, 4.0]) == 1.0  # all tied


def test_without_ties_it_is_scipys_exact_mann_whitney_and_with_ties_an_exact_permutation():
    rng = np.random.default_rng(SEED)
    for n, m in [(5, 5), (10, 5), (3, 3), (4, 7)]:
        x, y = rng.normal(size=n), rng.normal(size=m)
        assert stats.exact_p_value(x, y) == pytest.approx(scipy.stats.mannwhitneyu(
            x, y, method="exact", alternative="two-sided").pvalue)

    def distance(a, b, axis):  # |U - n m / 2|, U counting ties one half
        u = (a[..., :, None] > b[..., None, :]).sum((-1, -2)) \
            + 0.5 * (a[..., :, None] == b[..., None, :]).sum((-1, -2))
        return np.abs(u - a.shape[-1] * b.shape[-1] / 2)

    for n, m in [(5, 5), (4, 3), (2, 6)]:
        x, y = rng.integers(0, 3, n).astype(float), rng.integers(0, 3, m).astype(float)
        exact = scipy.stats.permutation_test((x, y), distance, vectorized=True,
                                             permutation_type="independent",
                                             n_resamples=np.inf, alternative="greater")
        assert stats.exact_p_value(x, y) == pytest.approx(exact.pvalue)


# --- Holm -----------------------------------------------------------------------------------

def test_holm_on_a_hand_worked_list():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1: 0.02, 0.03, 0.06, 0.04 -> 0.06 (never
    # below an earlier step), in the order given
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, 0.6]) == [1.0, 1.0]  # capped at 1
    assert stats.holm([0.02]) == [0.02]  # a family of one: the p-value itself
    assert stats.holm([]) == []


# --- error rates under the null -------------------------------------------------------------

@pytest.mark.parametrize(("n", "m"), RUN_COUNTS)
def test_the_false_positive_rate_of_one_comparison_is_at_most_alpha(n, m):
    p = null_p_values(n, m, (SINGLE,), SEED + 100 * n + m)
    rate = float(np.mean(p <= ALPHA))
    assert rate <= ALPHA + margin(SINGLE), rate
    if (n, m) == (5, 5):  # the test's exact size: p <= 0.05 at 2, 4 or 8 of the 252 splits
        assert abs(rate - 8 / 252) <= margin(SINGLE, 8 / 252), rate


@pytest.mark.parametrize(("n", "m", "size"), DECIDABLE)
def test_holm_holds_the_family_wise_rate_at_alpha_under_the_global_null(n, m, size):
    p = null_p_values(n, m, (FAMILIES, size), SEED + 7 * size)
    rate = float(np.mean(holm_rejects_any(p)))
    assert rate <= ALPHA + margin(FAMILIES), rate


def test_a_family_at_run_counts_no_exact_test_can_decide_never_has_a_verdict():
    undecidable = [f for f in COMMITTED["families"]
                   if all(stats.smallest_p_value(*r) > ALPHA for r in f["runs"])]
    assert undecidable and all(f["better"] == f["worse"] == 0 for f in undecidable)


def test_the_check_fails_the_uncorrected_rule_on_a_family_of_ten():
    """Each comparison at α alone, no correction: a family of 10 null comparisons gets a
    verdict far more often than α, and the family-wise check above would fail it."""
    for n, m in [(5, 5), (10, 10)]:
        p = null_p_values(n, m, (FAMILIES, 10), SEED + 7 * 10)
        uncorrected = float(np.mean((p <= ALPHA).any(axis=1)))
        assert uncorrected > ALPHA + margin(FAMILIES), uncorrected
        assert float(np.mean(holm_rejects_any(p))) <= ALPHA + margin(FAMILIES)
