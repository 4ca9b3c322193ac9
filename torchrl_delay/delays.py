"""Delay processes: how many steps late each generated state arrives.

A delay process draws, for every generated state s_n of every environment in a batch, an
integer delay d_n in {0, ..., max_delay}; s_n arrives at step n + d_n (the timing contract,
``docs/transforms.md``). Every process knows its ``max_delay`` (the support's upper end), its
``pmf()`` over {0, ..., max_delay} (the stationary marginal for processes with memory) and
its ``mean``, and samples from a seeded `torch.Generator`.

Processes with memory (a replayed trace, correlated lags) keep one state tensor per
environment, created by
[`DelayProcess.initial_state`][torchrl_delay.delays.DelayProcess.initial_state] and passed back in
and out of [`DelayProcess.sample`][torchrl_delay.delays.DelayProcess.sample], so that the transforms
can hold it beside their queues and reset it per environment
([`DelayProcess.reset_state`][torchrl_delay.delays.DelayProcess.reset_state]).
"""

from __future__ import annotations

import csv
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path

import torch

__all__ = [
    "ConstantDelay",
    "CorrelatedDelay",
    "DelayProcess",
    "EmpiricalDelay",
    "LogNormalDelay",
    "PmfDelay",
    "TraceDelay",
    "TruncatedPoissonDelay",
    "UniformDelay",
    "check_non_negative_int",
]

_PMF_TOLERANCE = 1e-6


def check_non_negative_int(value: object, name: str) -> int:
    """Returns ``value`` as an int, or raises a ``ValueError`` naming ``name``.

    Booleans and floats (even integral ones such as ``5.0``) are refused: a delay bound is a
    number of steps, and a float usually means a unit mix-up (seconds for steps).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):  # numpy ints too
        if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_floating_point():
            value = int(value)
        else:
            raise ValueError(
                f"{name} must be a non-negative integer number of steps (0, 1, 2, ...); "
                f"got {value!r} of type {type(value).__name__}"
            )
    if value < 0:
        raise ValueError(
            f"{name} must be a non-negative integer number of steps (0, 1, 2, ...); got {value}"
        )
    return int(value)


def _check_probability(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1]; got {value!r}")
    return float(value)


def _check_positive_finite(value: object, name: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
    return float(value)


def _short(value: object, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a message names a value, not a dump)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


class DelayProcess(ABC):
    """A source of integer observation delays, batched over environments.

    Subclasses define `max_delay`, [`pmf`][torchrl_delay.delays.DelayProcess.pmf] and
    [`sample`][torchrl_delay.delays.DelayProcess.sample]. ``sample`` never returns a value above
    ``max_delay``.

    Examples:
        Every process answers the same questions, and draws one delay per environment from a
        seeded generator:

        >>> import torch
        >>> from torchrl_delay import DelayProcess, UniformDelay
        >>> delay = UniformDelay(1, 3)
        >>> isinstance(delay, DelayProcess)
        True
        >>> delay.max_delay, delay.min_delay, round(delay.mean, 6), delay.quantile(0.5)
        (3, 1, 2.0, 2)
        >>> generator = torch.Generator().manual_seed(0)
        >>> delays, state = delay.sample(4, generator, delay.initial_state(4))
        >>> delays.shape, delays.dtype, bool(((delays >= 1) & (delays <= 3)).all())
        (torch.Size([4]), torch.int64, True)
        >>> state is None  # a memoryless process keeps no state
        True
    """

    max_delay: int

    @abstractmethod
    def pmf(self) -> torch.Tensor:
        """Probability of each delay 0, ..., max_delay (float64, sums to 1)."""

    @property
    def mean(self) -> float:
        """E[d] under [`pmf`][torchrl_delay.delays.DelayProcess.pmf]."""
        pmf = self.pmf()
        return float((pmf * torch.arange(pmf.numel(), dtype=pmf.dtype)).sum())

    @property
    def min_delay(self) -> int:
        """The smallest delay with positive probability (the paper's Δ_min)."""
        return int(torch.nonzero(self.pmf() > 0)[0])

    def quantile(self, q: float) -> int:
        """The smallest delay k with P(d <= k) >= q (a pseudo-maximum, paper Appendix A.2)."""
        q = _check_probability(q, "q")
        cdf = torch.cumsum(self.pmf(), 0)
        return int(
            torch.searchsorted(cdf, torch.tensor(q - 1e-12, dtype=cdf.dtype)).clamp_max(
                self.max_delay
            )
        )

    def initial_state(self, batch: int, device: torch.device | str = "cpu") -> torch.Tensor | None:
        """Per-environment memory of the process (``None`` for memoryless ones)."""
        return None

    def reset_state(self, state: torch.Tensor | None, mask: torch.Tensor) -> torch.Tensor | None:
        """Returns ``state`` with the environments in the bool ``mask`` (shape (batch,)) reset."""
        return state

    @abstractmethod
    def sample(
        self, batch: int, generator: torch.Generator, state: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Draws one delay per environment: (int64 tensor of shape (batch,), new state)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_delay={self.max_delay})"


class PmfDelay(DelayProcess):
    """A memoryless process given by its pmf over {0, ..., max_delay}; samples by inverse CDF."""

    def __init__(self, pmf: Sequence[float] | torch.Tensor, *, name: str = "pmf"):
        try:
            pmf = torch.as_tensor(pmf, dtype=torch.float64).flatten().clone()
        except (TypeError, ValueError, RuntimeError):
            raise ValueError(f"{name} must be a sequence of probabilities (numbers); got "
                             f"{_short(pmf)}") from None
        if pmf.numel() == 0:
            raise ValueError(f"{name} must hold at least one probability; got an empty pmf")
        bad = ~torch.isfinite(pmf) | (pmf < 0)
        if bad.any():
            raise ValueError(f"{name} entries must be finite and >= 0; got {int(bad.sum())} "
                             f"that are not, such as {pmf[bad][:3].tolist()}")
        total = float(pmf.sum())
        if abs(total - 1.0) > _PMF_TOLERANCE:
            raise ValueError(
                f"{name} must sum to 1 (within {_PMF_TOLERANCE}); got a sum of {total!r}"
            )
        pmf = pmf / total
        # Trailing zeros do not extend the support: max_delay is the last delay with mass.
        self.max_delay = int(torch.nonzero(pmf > 0)[-1])
        self._pmf = pmf[: self.max_delay + 1]
        self._cdf_by_device: dict[torch.device, torch.Tensor] = {}

    def pmf(self) -> torch.Tensor:
        return self._pmf.clone()

    def _cdf(self, device: torch.device) -> torch.Tensor:
        cdf = self._cdf_by_device.get(device)
        if cdf is None:
            cdf = torch.cumsum(self._pmf, 0).to(device=device, dtype=torch.float32)
            cdf[-1] = 1.0  # guard against rounding: every uniform draw lands in the support
            self._cdf_by_device[device] = cdf
        return cdf

    def sample(self, batch, generator, state=None):
        device = generator.device
        uniform = torch.rand(batch, generator=generator, device=device)
        # uniform < 1 = cdf[-1], so the index never passes max_delay.
        return torch.searchsorted(self._cdf(device), uniform, right=True), state


class ConstantDelay(PmfDelay):
    """Every state arrives exactly ``delay`` steps after it was generated.

    Examples:
        >>> import torch
        >>> from torchrl_delay import ConstantDelay
        >>> delay = ConstantDelay(2)
        >>> delay.max_delay, delay.pmf().tolist()
        (2, [0.0, 0.0, 1.0])
        >>> delay.sample(3, torch.Generator())[0].tolist()  # draws no random number
        [2, 2, 2]
    """

    def __init__(self, delay: int):
        self.delay = check_non_negative_int(delay, "delay")
        pmf = torch.zeros(self.delay + 1, dtype=torch.float64)
        pmf[-1] = 1.0
        super().__init__(pmf)

    def sample(self, batch, generator, state=None):
        # No random draw: a constant delay must not consume the generator's stream.
        return torch.full((batch,), self.delay, dtype=torch.long, device=generator.device), state

    def __repr__(self) -> str:
        return f"ConstantDelay(delay={self.delay})"


class UniformDelay(PmfDelay):
    """Uniform over the integers {low, ..., high}.

    The paper's definition samples from Λ = {1, ..., Δmax}, while its truncated Poisson
    includes 0: ``low`` states which one a run uses.

    Examples:
        >>> from torchrl_delay import UniformDelay
        >>> delay = UniformDelay(1, 3)  # the paper's Λ = {1, ..., Δmax}
        >>> delay.max_delay
        3
        >>> [round(p, 4) for p in delay.pmf().tolist()]  # P(d = 0), ..., P(d = 3)
        [0.0, 0.3333, 0.3333, 0.3333]
        >>> UniformDelay(0, 3).pmf().tolist()
        [0.25, 0.25, 0.25, 0.25]
    """

    def __init__(self, low: int, high: int):
        self.low = check_non_negative_int(low, "low")
        self.high = check_non_negative_int(high, "high")
        if self.high < self.low:
            raise ValueError(
                f"high must be >= low (uniform over {{low, ..., high}}); got low={low}, high={high}"
            )
        pmf = torch.zeros(self.high + 1, dtype=torch.float64)
        pmf[self.low :] = 1.0 / (self.high - self.low + 1)
        super().__init__(pmf)

    def __repr__(self) -> str:
        return f"UniformDelay(low={self.low}, high={self.high})"


class TruncatedPoissonDelay(PmfDelay):
    """Poisson(rate) truncated to {0, ..., max_delay} and renormalised (paper Section 4.2).

    Examples:
        >>> from torchrl_delay import TruncatedPoissonDelay
        >>> delay = TruncatedPoissonDelay(rate=2.0, max_delay=5)
        >>> delay.max_delay, delay.pmf().shape, round(float(delay.pmf().sum()), 6)
        (5, torch.Size([6]), 1.0)
        >>> round(delay.mean, 3)  # below the rate: the tail beyond 5 is cut off
        1.927
    """

    def __init__(self, rate: float, max_delay: int):
        self.rate = _check_positive_finite(rate, "rate")
        cap = check_non_negative_int(max_delay, "max_delay")
        k = torch.arange(cap + 1, dtype=torch.float64)
        log_pois = -self.rate + k * math.log(self.rate) - torch.lgamma(k + 1)
        pmf = torch.softmax(log_pois, 0)  # normalises over the truncated support, stably
        super().__init__(pmf)
        self.max_delay = cap  # keep the stated cap even if the tail underflows to zero
        self._pmf = torch.nn.functional.pad(self._pmf, (0, cap + 1 - self._pmf.numel()))

    def __repr__(self) -> str:
        return f"TruncatedPoissonDelay(rate={self.rate}, max_delay={self.max_delay})"


class LogNormalDelay(PmfDelay):
    """A long-tailed process: exp(N(mu, sigma^2)) rounded to the nearest step, capped.

    P(d = k) = P(k - 1/2 <= X < k + 1/2) for X ~ LogNormal(mu, sigma), k < cap, and the whole
    tail beyond cap - 1/2 sits at ``cap``. Its cap is usually far above any Δmax an agent
    would wait for: use [`quantile`][torchrl_delay.delays.DelayProcess.quantile] for a
    pseudo-maximum (paper Appendix A.2).

    Examples:
        >>> from torchrl_delay import LogNormalDelay
        >>> delay = LogNormalDelay(mu=1.0, sigma=0.5, cap=50)
        >>> delay.max_delay  # the cap: far above what an agent would wait for
        50
        >>> delay.quantile(0.99)  # a pseudo-maximum: P(d <= 9) >= 0.99
        9
    """

    def __init__(self, mu: float, sigma: float, cap: int):
        if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not math.isfinite(mu):
            raise ValueError(f"mu must be a finite number (log-scale location); got {mu!r}")
        self.mu = float(mu)
        self.sigma = _check_positive_finite(sigma, "sigma")
        cap = check_non_negative_int(cap, "cap")
        edges = torch.arange(cap + 1, dtype=torch.float64) + 0.5  # upper edge of each bin
        z = (torch.log(edges) - self.mu) / self.sigma
        cdf = torch.special.ndtr(z)
        cdf[-1] = 1.0
        pmf = torch.diff(cdf, prepend=torch.zeros(1, dtype=torch.float64))
        super().__init__(pmf.clamp_min(0.0) / pmf.clamp_min(0.0).sum())
        self.cap = cap

    def __repr__(self) -> str:
        return f"LogNormalDelay(mu={self.mu}, sigma={self.sigma}, cap={self.cap})"


class EmpiricalDelay(PmfDelay):
    """Any pmf over {0, ..., len(pmf) - 1}, e.g. a histogram of measured latencies.

    Examples:
        >>> from torchrl_delay import EmpiricalDelay
        >>> EmpiricalDelay([0.5, 0.0, 0.5]).max_delay
        2
        >>> EmpiricalDelay.from_counts([3, 1]).pmf().tolist()  # 3 states on time, 1 a step late
        [0.75, 0.25]
    """

    def __init__(self, pmf: Sequence[float] | torch.Tensor):
        super().__init__(pmf, name="pmf")

    @classmethod
    def from_counts(cls, counts: Sequence[int] | torch.Tensor) -> EmpiricalDelay:
        counts = torch.as_tensor(counts, dtype=torch.float64)
        if (counts < 0).any() or counts.sum() <= 0:
            raise ValueError(f"counts must be >= 0 with a positive total; got {counts.tolist()}")
        return cls(counts / counts.sum())


class TraceDelay(DelayProcess):
    """Replays a recorded sequence of delays (in steps), one entry per generated state.

    Each environment walks the trace from the start and wraps around at its end; the walk
    goes on across episode resets (a network does not restart when the robot does).
    ``max_delay`` defaults to the trace's maximum; a smaller cap is an error, not a clip.

    Examples:
        >>> import torch
        >>> from torchrl_delay import TraceDelay
        >>> trace = TraceDelay([1, 2, 0])
        >>> trace.max_delay
        2
        >>> state = trace.initial_state(2)  # two environments, each at the trace's start
        >>> for _ in range(4):
        ...     delays, state = trace.sample(2, torch.Generator(), state)
        ...     print(delays.tolist())
        [1, 1]
        [2, 2]
        [0, 0]
        [1, 1]
    """

    def __init__(self, delays: Sequence[int] | torch.Tensor, max_delay: int | None = None):
        try:
            trace = torch.as_tensor(delays)
        except (TypeError, ValueError, RuntimeError):
            raise ValueError(f"delays must be a 1-D sequence of integers; got "
                             f"{_short(delays)}") from None
        if trace.ndim != 1 or trace.numel() == 0:
            raise ValueError(
                "delays must be a non-empty 1-D sequence of integers; "
                f"got shape {tuple(trace.shape)}"
            )
        if trace.is_floating_point():
            if not torch.isfinite(trace).all():
                raise ValueError("delays must be finite whole numbers of steps; got "
                                 f"{trace[~torch.isfinite(trace)][:3].tolist()}")
            if not torch.equal(trace, trace.round()):
                raise ValueError(
                    "delays must be whole numbers of steps; got non-integer values such as "
                    f"{trace[trace != trace.round()][:3].tolist()}"
                )
        elif trace.dtype == torch.bool:
            raise ValueError("delays must be integers, not booleans")
        trace = trace.long()
        if (trace < 0).any():
            raise ValueError(f"delays must be >= 0; got {trace[trace < 0][:3].tolist()}")
        observed_max = int(trace.max())
        if max_delay is None:
            max_delay = observed_max
        max_delay = check_non_negative_int(max_delay, "max_delay")
        if observed_max > max_delay:
            raise ValueError(
                f"delays must all be <= max_delay={max_delay}; the trace holds {observed_max} "
                f"(at index {int(torch.argmax(trace))}). Raise max_delay or clean the trace."
            )
        self.max_delay = max_delay
        self.trace = trace
        self._trace_by_device: dict[torch.device, torch.Tensor] = {}

    @classmethod
    def from_csv(
        cls, path: str | Path, column: str | int = 0, max_delay: int | None = None
    ) -> TraceDelay:
        """Reads one column (by header name or index) of integer delays from a CSV file;
        blank lines are skipped."""
        with open(path, newline="") as file:
            lines = [(number, row) for number, row in enumerate(csv.reader(file), start=1)
                     if any(cell.strip() for cell in row)]
        if not lines:
            raise ValueError(f"path {str(path)!r} holds no rows")
        header, body = lines[0][1], lines[1:]
        if isinstance(column, str):
            if column not in header:
                raise ValueError(f"column {column!r} is not in the CSV header {header}")
            index = header.index(column)
        else:
            index = column
            if isinstance(index, bool) or not isinstance(index, numbers.Integral) \
                    or not 0 <= index < len(header):
                raise ValueError(f"column: got {column!r}; allowed: a header name or an index "
                                 f"in 0..{len(header) - 1} ({str(path)!r} has {len(header)} "
                                 "columns)")
            try:
                float(header[index])
                body = lines  # no header line
            except ValueError:
                pass
        values = []
        for line_number, row in body:
            try:
                values.append(float(row[index]))
            except (ValueError, IndexError) as error:
                raise ValueError(
                    f"column {column!r} of {str(path)!r}, line {line_number}: not a number ({row})"
                ) from error
        return cls(torch.tensor(values), max_delay=max_delay)

    def pmf(self) -> torch.Tensor:
        counts = torch.bincount(self.trace, minlength=self.max_delay + 1).double()
        return counts / counts.sum()

    def initial_state(self, batch, device="cpu"):
        return torch.zeros(batch, dtype=torch.long, device=device)

    def sample(self, batch, generator, state=None):
        if state is None:
            raise ValueError("state must be the position tensor from initial_state()")
        trace = self._trace_by_device.get(state.device)
        if trace is None:
            trace = self._trace_by_device.setdefault(state.device, self.trace.to(state.device))
        delays = trace[state]
        return delays, (state + 1) % trace.numel()

    def __repr__(self) -> str:
        return f"TraceDelay(len={self.trace.numel()}, max_delay={self.max_delay})"


class CorrelatedDelay(DelayProcess):
    """Temporally correlated lags: keep the previous lag with probability ``p_hold``.

    Otherwise a fresh lag is drawn from ``base`` (memoryless). The chain's stationary law is
    ``base``'s pmf, so [`pmf`][torchrl_delay.delays.DelayProcess.pmf] and
    [`mean`][torchrl_delay.delays.DelayProcess.mean] are the base's. The first state of an episode
    always draws afresh.

    Examples:
        >>> import torch
        >>> from torchrl_delay import CorrelatedDelay, UniformDelay
        >>> delay = CorrelatedDelay(UniformDelay(0, 4), p_hold=0.9)
        >>> torch.equal(delay.pmf(), UniformDelay(0, 4).pmf())  # the base's stationary law
        True
        >>> always = CorrelatedDelay(UniformDelay(0, 4), p_hold=1.0)
        >>> generator = torch.Generator().manual_seed(0)
        >>> state = always.initial_state(1)
        >>> lags = []
        >>> for _ in range(6):
        ...     lag, state = always.sample(1, generator, state)
        ...     lags.append(int(lag))
        >>> len(set(lags))  # p_hold=1 keeps the episode's first lag
        1
    """

    def __init__(self, base: PmfDelay, p_hold: float):
        if not isinstance(base, PmfDelay):
            raise ValueError(
                "base must be a memoryless pmf process (ConstantDelay, UniformDelay, "
                f"TruncatedPoissonDelay, LogNormalDelay, EmpiricalDelay); got {base!r}"
            )
        self.base = base
        self.p_hold = _check_probability(p_hold, "p_hold")
        self.max_delay = base.max_delay

    def pmf(self) -> torch.Tensor:
        return self.base.pmf()

    def initial_state(self, batch, device="cpu"):
        return torch.full((batch,), -1, dtype=torch.long, device=device)  # -1: no previous lag

    def reset_state(self, state, mask):
        return torch.where(mask, torch.full_like(state, -1), state)

    def sample(self, batch, generator, state=None):
        if state is None:
            raise ValueError("state must be the previous-lag tensor from initial_state()")
        fresh, _ = self.base.sample(batch, generator)
        hold = torch.rand(batch, generator=generator, device=generator.device) < self.p_hold
        delays = torch.where(hold & (state >= 0), state, fresh)
        return delays, delays

    def __repr__(self) -> str:
        return f"CorrelatedDelay(base={self.base!r}, p_hold={self.p_hold})"
