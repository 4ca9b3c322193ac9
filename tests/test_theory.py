"""The paper's theory, checked on exact solutions of small delayed MDPs.

Lemma 3.2 and Theorem 3.3 hold on every MDP tried. Theorem 3.4 does not: its proof subtracts
an upper bound of J*_max as if it were a lower bound, and the counterexamples below (one built
by hand, one found among random MDPs) are kept as expected failures.
"""

from __future__ import annotations

import pytest
import torch
from conftest import examples
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from torchrl_delay import EmpiricalDelay, UniformDelay
from torchrl_delay.theory import (
    FiniteMDP,
    distribution_bound,
    distribution_free_bound,
    meta_performance,
    one_step_memory_mdp,
    optimal_performance,
    optimal_performances,
    pairwise_bound,
    random_mdp,
    trivial_bound,
)

TOLERANCE = 1e-9


@st.composite
def mdps(draw):
    n_states = draw(st.integers(1, 5))
    n_actions = draw(st.integers(1, 3))
    gamma = draw(st.floats(0.01, 0.99))
    seed = draw(st.integers(0, 2**31 - 1))
    generator = torch.Generator()
    generator.manual_seed(seed)
    return random_mdp(n_states, n_actions, gamma, generator)


@st.composite
def delay_processes(draw, max_delay: int, low: int = 0):
    weights = draw(st.lists(st.floats(0.0, 1.0), min_size=max_delay + 1, max_size=max_delay + 1))
    weights = torch.tensor(weights, dtype=torch.float64)
    weights[:low] = 0.0
    weights[max_delay] += 0.05  # Δmax is in the support
    return EmpiricalDelay(weights / weights.sum())


# ------------------------------------------------------------------ hand-built MDPs
@pytest.mark.parametrize("gamma", [0.3, 0.9, 0.99])
def test_one_step_memory_mdp_matches_the_hand_derivation(gamma):
    """s_t = (b_t, b_{t-1}), reward for a_t = b_{t-1}: delay 1 still reveals b_{t-1}."""
    performances = optimal_performances(one_step_memory_mdp(gamma, r_max=2.0), 4)
    by_hand = [2 / (1 - gamma), gamma * 2 / (1 - gamma)] + [
        gamma**d * 2 / (2 * (1 - gamma)) for d in range(2, 5)
    ]
    torch.testing.assert_close(performances, torch.tensor(by_hand, dtype=torch.float64))


@pytest.mark.parametrize("gamma", [0.5, 0.95])
def test_self_driven_mdp_loses_only_the_cold_start(gamma):
    """Two states, the next state is the action, reward 1 in state 1. The agent knows its own
    actions, so from step 1 on it knows the state whatever the delay: delay Δ >= 1 only loses
    the first Δ rewards, J*_Δ = γ^Δ / (1 - γ); delay 0 also collects ρ(1) at t = 0."""
    transition = torch.zeros(2, 2, 2, dtype=torch.float64)
    transition[:, 0, 0] = transition[:, 1, 1] = 1.0
    reward = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
    mdp = FiniteMDP(transition, reward, torch.tensor([0.5, 0.5]), gamma)
    expected = [0.5 + gamma / (1 - gamma)] + [gamma**d / (1 - gamma) for d in range(1, 5)]
    torch.testing.assert_close(
        optimal_performances(mdp, 4), torch.tensor(expected, dtype=torch.float64)
    )


def test_solver_handles_the_largest_size_the_checks_use():
    generator = torch.Generator()
    generator.manual_seed(0)
    mdp = random_mdp(5, 3, 0.99, generator)
    value = optimal_performance(mdp, 4)  # 405 augmented states
    assert 0 <= value <= mdp.r_max * 0.99**4 / (1 - 0.99) + TOLERANCE


# ------------------------------------------------------------------ Lemma 3.2, Theorem 3.3
@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mdps(), st.integers(1, 4))
def test_lemma_3_2_optimal_performance_does_not_increase_with_delay(mdp, max_delay):
    performances = optimal_performances(mdp, max_delay)
    assert (performances[1:] <= performances[:-1] + TOLERANCE).all(), performances


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mdps(), st.integers(1, 4))
def test_theorem_3_3_pairwise_bound_holds(mdp, max_delay):
    performances = optimal_performances(mdp, max_delay)
    for a in range(max_delay + 1):
        for b in range(max_delay + 1):
            gap = abs(float(performances[a] - performances[b]))
            assert gap <= pairwise_bound(mdp.gamma, mdp.r_max, a, b) + TOLERANCE


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_theorem_3_3_distribution_bound_holds(data):
    mdp = data.draw(mdps())
    max_delay = data.draw(st.integers(1, 4))
    process = data.draw(delay_processes(max_delay, low=data.draw(st.integers(0, max_delay))))
    performances = optimal_performances(mdp, max_delay)
    gap = meta_performance(performances, process) - float(performances[max_delay])
    assert -TOLERANCE <= gap <= distribution_bound(mdp.gamma, mdp.r_max, process) + TOLERANCE
    # and the bound we add, which holds by the cold start alone
    assert gap <= trivial_bound(mdp.gamma, mdp.r_max, process) + TOLERANCE


# ------------------------------------------------------------------ Theorem 3.4
@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_theorem_3_4_lower_side_holds(data):
    """0 <= J_meta - J*_max: the left half of Theorem 3.4 (from Lemma 3.2) is sound."""
    mdp = data.draw(mdps())
    max_delay = data.draw(st.integers(1, 4))
    process = data.draw(delay_processes(max_delay))
    performances = optimal_performances(mdp, max_delay)
    assert meta_performance(performances, process) - float(performances[max_delay]) >= -TOLERANCE


def theorem_3_4_holds(mdp: FiniteMDP, process) -> bool:
    performances = optimal_performances(mdp, process.max_delay)
    gap = meta_performance(performances, process) - float(performances[process.max_delay])
    return gap <= distribution_free_bound(mdp.gamma, mdp.r_max, process.max_delay) + TOLERANCE


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,  # the bound's violation, not a solver crash
    reason=(
        "Theorem 3.4 is false: with γ = 0.9 and delays uniform on {1, 2} (the paper's Λ), the "
        "one-step-memory MDP has J_meta - J*_max = 0.5 (J*_1 - J*_2) = 0.5 (9 - 4.05) = 2.475 > "
        "R_max (1 - γ^2) / (1 - γ) = 1.9. The proof's step J*_Δ - J*_max <= R_max (Σ_{k>=Δ} γ^k "
        "- Σ_{k>=Δmax} γ^k) needs J*_max >= Σ_{k>=Δmax} γ^k R_max, a lower bound it never shows."
    ),
)
def test_theorem_3_4_on_the_one_step_memory_mdp():
    assert theorem_3_4_holds(one_step_memory_mdp(0.9), UniformDelay(1, 2))


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,  # the bound's violation, not a solver crash
    reason=(
        "Theorem 3.4 is false on this random 3-state, 3-action MDP too (γ = 0.761, delays 0 or 1 "
        "w.p. 0.853 / 0.147): J_meta - J*_1 = 1.075 > R_max (1 - γ^1) / (1 - γ) = R_max. "
        "These delays are outside the paper's support {1, ..., Δmax}. Found by a search over "
        "300 random MDPs, 3 of which broke the bound."
    ),
)
def test_theorem_3_4_on_a_random_counterexample():
    generator = torch.Generator()
    generator.manual_seed(153)
    torch.randint(1, 6, (1,), generator=generator)  # replay the search's draws
    torch.randint(1, 4, (1,), generator=generator)
    torch.randint(1, 5, (1,), generator=generator)
    gamma = float(torch.rand(1, generator=generator)) * 0.98 + 0.01
    mdp = random_mdp(3, 3, gamma, generator)
    weights = torch.rand(2, generator=generator, dtype=torch.float64)
    assert theorem_3_4_holds(mdp, EmpiricalDelay(weights / weights.sum()))


def test_bounds_by_hand_for_the_paper_uniform_delays():
    """Uniform on {0, ..., 5}, γ = 0.99, R_max = 1: Δmin = 0 and E[Δ] = 2.5, so Theorem 3.3
    gives (5 - 2.5) / 0.01 = 250 and Theorem 3.4 gives (1 - 0.99^5) / 0.01 = 4.90...; our
    trivial bound is E[γ^Δ] / 0.01 = (1 - 0.99^6) / (6 * 0.01^2) = 97.5..."""
    process = UniformDelay(0, 5)
    assert distribution_bound(0.99, 1.0, process) == pytest.approx(250.0)
    assert distribution_free_bound(0.99, 1.0, 5) == pytest.approx((1 - 0.99**5) / 0.01)
    assert trivial_bound(0.99, 1.0, process) == pytest.approx((1 - 0.99**6) / (6 * 0.01**2))
    assert pairwise_bound(0.5, 2.0, 3, 1) == pytest.approx(0.5 / 0.5 * 2.0 * 2)


# ------------------------------------------------------------------ bad input
BAD = [
    (lambda: pairwise_bound(1.0, 1.0, 1, 2), "gamma must be a discount factor"),
    (lambda: pairwise_bound(0.0, 1.0, 1, 2), "gamma must be a discount factor"),
    (lambda: pairwise_bound(0.9, -1.0, 1, 2), "r_max must be a finite reward bound"),
    (lambda: pairwise_bound(0.9, 1.0, -1, 2), "delay_a must be a non-negative integer"),
    (lambda: distribution_bound(0.9, 1.0, 5), "process must be a torchrl_delay"),
    (lambda: distribution_free_bound(0.9, 1.0, 2.5), "max_delay must be a non-negative integer"),
    (
        lambda: FiniteMDP(torch.ones(2, 1, 2), torch.zeros(2, 1), torch.ones(2) / 2, 0.9),
        "must be >= 0 and sum to 1",
    ),
    (
        lambda: FiniteMDP(torch.ones(2, 1, 2) / 2, torch.zeros(3, 1), torch.ones(2) / 2, 0.9),
        "reward must have shape",
    ),
    (
        lambda: FiniteMDP(torch.ones(2, 1, 2) / 2, -torch.ones(2, 1), torch.ones(2) / 2, 0.9),
        "reward must be >= 0",
    ),
    (
        lambda: FiniteMDP(torch.ones(2, 1, 2) / 2, torch.zeros(2, 1), torch.ones(2), 0.9),
        "initial must be a distribution",
    ),
    (lambda: optimal_performance(one_step_memory_mdp(0.9), -1), "delay must be a non-negative"),
]


@pytest.mark.parametrize(("make", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_theory_arguments_raise(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_theorem_3_4_fails_inside_the_papers_support_on_a_two_state_two_action_mdp():
    """Draw 1297 of ``benchmarks/theorem_3_4_search.py --mdps 3000 --seed 1``: delays on
    {1, 2} (no mass on 0), 2 states, 2 actions; the gap exceeds the bound (asserted, not
    expected to fail)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from theorem_3_4_search import draw, gap_and_bound

    generator = torch.Generator()
    generator.manual_seed(1)
    for _ in range(1297):
        draw(generator, 2)
    mdp, process = draw(generator, 2)
    assert mdp.reward.shape == (2, 2) and process.pmf()[0] == 0 and process.max_delay == 2
    gap, bound = gap_and_bound(mdp, process)
    assert gap > bound + 0.2  # 2.211 > 1.955
