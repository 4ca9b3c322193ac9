"""Delay processes: pmf and mean against closed forms, sampling against the pmf, seeding,
and the errors bad arguments raise."""

from __future__ import annotations

import math

import pytest
import torch

from torchrl_delay import DelayedObservation
from torchrl_delay.delays import (
    ConstantDelay,
    CorrelatedDelay,
    EmpiricalDelay,
    LogNormalDelay,
    TraceDelay,
    TruncatedPoissonDelay,
    UniformDelay,
)

N_SAMPLES = 200_000


# Per-bin tolerance: 5 standard errors of a frequency estimated from N_SAMPLES draws.
def tolerance(p: torch.Tensor) -> torch.Tensor:
    return 5 * torch.sqrt(p * (1 - p) / N_SAMPLES) + 1e-12


def generator(seed: int = 0) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(seed)
    return g


def frequencies(process, batch: int = N_SAMPLES) -> torch.Tensor:
    state = process.initial_state(batch)
    delays, _ = process.sample(batch, generator(), state)
    return torch.bincount(delays, minlength=process.max_delay + 1).double() / batch


PROCESSES = [
    ConstantDelay(4),
    UniformDelay(0, 5),
    UniformDelay(2, 7),
    TruncatedPoissonDelay(3.0, 10),
    TruncatedPoissonDelay(9.0, 10),
    LogNormalDelay(1.0, 0.8, 30),
    EmpiricalDelay([0.1, 0.0, 0.6, 0.3]),
]


def test_constant_pmf_and_mean():
    process = ConstantDelay(4)
    assert process.pmf().tolist() == [0, 0, 0, 0, 1]
    assert process.mean == 4 and process.max_delay == 4 and process.min_delay == 4


def test_uniform_pmf_and_mean():
    process = UniformDelay(2, 7)
    assert torch.allclose(process.pmf(), torch.tensor([0, 0] + [1 / 6] * 6, dtype=torch.float64))
    assert process.mean == pytest.approx(4.5)
    assert (process.min_delay, process.max_delay) == (2, 7)


@pytest.mark.parametrize("rate", [0.5, 1.0, 3.0, 5.0, 9.0])
def test_truncated_poisson_pmf_and_mean_match_closed_form(rate):
    cap = 10
    weights = [math.exp(-rate) * rate**k / math.factorial(k) for k in range(cap + 1)]
    expected = torch.tensor(weights, dtype=torch.float64) / sum(weights)
    process = TruncatedPoissonDelay(rate, cap)
    torch.testing.assert_close(process.pmf(), expected, rtol=1e-12, atol=1e-15)
    # E[X | X <= cap] = rate * P(X <= cap - 1) / P(X <= cap) for X ~ Poisson(rate).
    closed_mean = rate * sum(weights[:cap]) / sum(weights)
    assert process.mean == pytest.approx(closed_mean, rel=1e-12)


def test_lognormal_pmf_matches_the_rounded_log_normal_cdf():
    mu, sigma, cap = 1.0, 0.8, 30

    def cdf(x):
        return 0.5 * (1 + math.erf((math.log(x) - mu) / (sigma * math.sqrt(2))))

    expected = [cdf(0.5)] + [cdf(k + 0.5) - cdf(k - 0.5) for k in range(1, cap)]
    expected.append(1 - cdf(cap - 0.5))  # the tail beyond the cap sits at the cap
    process = LogNormalDelay(mu, sigma, cap)
    torch.testing.assert_close(process.pmf(), torch.tensor(expected, dtype=torch.float64))
    # A long tail: the 0.99 quantile is far above the median (exp(mu) ~ 2.7).
    assert process.quantile(0.5) == 3 and process.quantile(0.99) >= 14


def test_quantile_is_the_smallest_delay_whose_cdf_reaches_q():
    process = EmpiricalDelay([0.1, 0.0, 0.6, 0.3])
    assert [process.quantile(q) for q in (0.05, 0.1, 0.11, 0.7, 0.71, 1.0)] == [0, 0, 2, 2, 3, 3]


@pytest.mark.parametrize("process", PROCESSES, ids=repr)
def test_sampled_frequencies_match_the_pmf(process):
    freq = frequencies(process)
    pmf = process.pmf()
    assert ((freq - pmf).abs() <= tolerance(pmf)).all(), (freq, pmf)
    # the mean too (5 standard errors)
    values = torch.arange(pmf.numel(), dtype=torch.float64)
    std = math.sqrt(float((pmf * (values - process.mean) ** 2).sum()))
    assert abs(float((freq * values).sum()) - process.mean) <= 5 * std / math.sqrt(N_SAMPLES)


@pytest.mark.parametrize("process", PROCESSES, ids=repr)
def test_same_seed_gives_the_same_delays(process):
    a, _ = process.sample(1000, generator(7), process.initial_state(1000))
    b, _ = process.sample(1000, generator(7), process.initial_state(1000))
    c, _ = process.sample(1000, generator(8), process.initial_state(1000))
    assert torch.equal(a, b)
    if process.pmf().max() < 1:
        assert not torch.equal(a, c)


def test_constant_delay_consumes_no_randomness():
    g = generator(3)
    ConstantDelay(5).sample(10, g)
    assert torch.equal(torch.rand(4, generator=g), torch.rand(4, generator=generator(3)))


def test_trace_replays_in_order_per_environment_and_wraps():
    process = TraceDelay([3, 0, 2])
    state = process.initial_state(2)
    seen = []
    for _ in range(5):
        delays, state = process.sample(2, generator(), state)
        seen.append(delays.tolist())
    assert seen == [[3, 3], [0, 0], [2, 2], [3, 3], [0, 0]]
    assert process.max_delay == 3
    torch.testing.assert_close(
        process.pmf(), torch.tensor([1 / 3, 0, 1 / 3, 1 / 3], dtype=torch.float64)
    )


def test_trace_loads_from_csv(tmp_path):
    path = tmp_path / "latency.csv"
    path.write_text("time_s,delay_steps\n0.0,1\n0.05,4\n0.10,2\n")
    process = TraceDelay.from_csv(path, column="delay_steps")
    assert process.trace.tolist() == [1, 4, 2] and process.max_delay == 4
    headerless = tmp_path / "plain.csv"
    headerless.write_text("2\n0\n5\n")
    assert TraceDelay.from_csv(headerless).trace.tolist() == [2, 0, 5]


def test_correlated_lags_keep_the_base_pmf_and_hold_with_the_stated_probability():
    base = UniformDelay(0, 4)
    process = CorrelatedDelay(base, p_hold=0.7)
    batch, steps = 2000, 60
    state = process.initial_state(batch)
    g = generator(1)
    draws = []
    for _ in range(steps):
        delays, state = process.sample(batch, g, state)
        draws.append(delays)
    draws = torch.stack(draws)  # (steps, batch)
    freq = torch.bincount(draws.flatten(), minlength=5).double() / draws.numel()
    assert ((freq - base.pmf()).abs() < 0.01).all()
    # P(d_{n+1} = d_n) = p + (1 - p) * sum_k p_k^2
    expected_same = 0.7 + 0.3 * float((base.pmf() ** 2).sum())
    same = float((draws[1:] == draws[:-1]).double().mean())
    assert abs(same - expected_same) < 0.01
    # A reset draws afresh for the reset environments only.
    reset = torch.zeros(batch, dtype=torch.bool)
    reset[:10] = True
    assert (process.reset_state(state, reset)[:10] == -1).all()
    assert torch.equal(process.reset_state(state, reset)[10:], state[10:])


# ----------------------------------------------------------------------- bad input
BAD_ARGUMENTS = [
    (lambda: ConstantDelay(-1), "delay must be a non-negative integer"),
    (lambda: ConstantDelay(2.5), "delay must be a non-negative integer"),
    (lambda: ConstantDelay(3.0), "delay must be a non-negative integer"),
    (lambda: ConstantDelay(True), "delay must be a non-negative integer"),
    (lambda: ConstantDelay("3"), "delay must be a non-negative integer"),
    (lambda: UniformDelay(5, 2), "high must be >= low"),
    (lambda: UniformDelay(-1, 2), "low must be a non-negative integer"),
    (lambda: UniformDelay(0, 2.0), "high must be a non-negative integer"),
    (lambda: TruncatedPoissonDelay(0.0, 5), "rate must be a finite number > 0"),
    (lambda: TruncatedPoissonDelay(-2.0, 5), "rate must be a finite number > 0"),
    (lambda: TruncatedPoissonDelay(float("nan"), 5), "rate must be a finite number > 0"),
    (lambda: TruncatedPoissonDelay(float("inf"), 5), "rate must be a finite number > 0"),
    (lambda: TruncatedPoissonDelay(2.0, -3), "max_delay must be a non-negative integer"),
    (lambda: LogNormalDelay(1.0, 0.0, 10), "sigma must be a finite number > 0"),
    (lambda: LogNormalDelay(float("nan"), 1.0, 10), "mu must be a finite number"),
    (lambda: LogNormalDelay(1.0, 1.0, -1), "cap must be a non-negative integer"),
    (lambda: EmpiricalDelay([0.5, 0.4]), "pmf must sum to 1"),
    (lambda: EmpiricalDelay([1.2, -0.2]), "pmf entries must be finite and >= 0"),
    (lambda: EmpiricalDelay([]), "pmf must hold at least one probability"),
    (lambda: EmpiricalDelay([float("nan"), 1.0]), "pmf entries must be finite and >= 0"),
    (lambda: TraceDelay([1, 7, 2], max_delay=5), "delays must all be <= max_delay=5"),
    (lambda: TraceDelay([1, -1]), "delays must be >= 0"),
    (lambda: TraceDelay([1.5, 2.0]), "delays must be whole numbers of steps"),
    (lambda: TraceDelay([]), "delays must be a non-empty 1-D sequence"),
    (lambda: TraceDelay([[1, 2]]), "delays must be a non-empty 1-D sequence"),
    (lambda: CorrelatedDelay(UniformDelay(0, 3), 1.5), "p_hold must be a probability in"),
    (lambda: CorrelatedDelay(TraceDelay([1, 2]), 0.5), "base must be a memoryless pmf"),
    (lambda: UniformDelay(0, 3).quantile(2.0), "q must be a probability in"),
]


@pytest.mark.parametrize(("make", "message"), BAD_ARGUMENTS, ids=[m for _, m in BAD_ARGUMENTS])
def test_bad_arguments_raise_naming_the_argument_and_the_allowed_values(make, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
        make()


def test_trace_csv_errors_name_the_column_and_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("delay\n1\nfast\n")
    with pytest.raises(ValueError, match=r"column 'delay' of .*line 3: not a number"):
        TraceDelay.from_csv(path, column="delay")
    with pytest.raises(ValueError, match="column 'lag' is not in the CSV header"):
        TraceDelay.from_csv(path, column="lag")


def test_an_empirical_delay_from_counts_is_their_normalised_histogram():
    process = EmpiricalDelay.from_counts([2, 0, 6, 2])
    assert torch.allclose(process.pmf(), torch.tensor([0.2, 0.0, 0.6, 0.2], dtype=torch.float64))
    assert process.max_delay == 3 and process.min_delay == 0
    for counts in ([0, 0], [1, -1]):
        with pytest.raises(ValueError, match="counts must be >= 0 with a positive total"):
            EmpiricalDelay.from_counts(counts)


# --- messages for a user's mistakes ----------------------------------------------------------

def test_numpy_integers_are_integers():
    import numpy as np

    assert UniformDelay(np.int64(0), np.int64(5)).max_delay == 5


@pytest.mark.parametrize(("make", "message"), [
    (lambda: DelayedObservation(UniformDelay(0, 2), "latest", info="bogus"),
     r"got \['bogus'\]"),
    (lambda: TraceDelay([float("inf")]),
     r"delays must be finite whole numbers of steps; got \[inf\]"),
    (lambda: EmpiricalDelay([float("nan")] * 10000),
     r"got 10000 that are not, such as \[nan, nan, nan\]$"),
    (lambda: EmpiricalDelay(["a"]),
     r"pmf must be a sequence of probabilities \(numbers\); got \['a'\]"),
    (lambda: DelayedObservation(UniformDelay(0, 2), "latest", seed=1.5),
     r"seed must be None or an integer; got 1.5"),
    (lambda: DelayedObservation(UniformDelay(0, 2), "latest", noop_action=float("nan")),
     r"noop_action must be finite; got nan"),
])
def test_a_bad_argument_is_one_short_message_naming_it(make, message):
    with pytest.raises(ValueError, match=message) as caught:
        make()
    assert len(str(caught.value)) < 300


def test_a_trace_csv_skips_blank_lines_and_names_a_column_out_of_range(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("ticks,ms\n1,10\n\n2,20\n   \n")
    assert TraceDelay.from_csv(path, column="ticks").trace.tolist() == [1, 2]
    with pytest.raises(ValueError, match=r"column: got 5; allowed: a header name or an index "
                                         r"in 0..1"):
        TraceDelay.from_csv(path, column=5)
    (tmp_path / "bad.csv").write_text("ticks\n1\n\nx\n")
    with pytest.raises(ValueError, match=r"line 4: not a number"):
        TraceDelay.from_csv(tmp_path / "bad.csv", column="ticks")
