"""One-line constructors for the agents of the paper, as transforms.

Each returns a [`DelayedObservation`][torchrl_delay.transforms.DelayedObservation] configured for
one way of using delayed states; compose it with ``TransformedEnv`` like any TorchRL transform.
"""

from __future__ import annotations

from torchrl_delay.delays import ConstantDelay, DelayProcess
from torchrl_delay.transforms import DelayedObservation

__all__ = ["conservative_agent", "constant_delay_agent", "latest_agent", "normal_agent"]


def conservative_agent(
    delay: DelayProcess, max_delay: int | None = None, late: str = "raise", **kwargs
) -> DelayedObservation:
    """Uses s_{t-Δ} at every t >= Δ (Δ = ``max_delay``, default the process's maximum)."""
    return DelayedObservation(delay, "conservative", max_delay=max_delay, late=late, **kwargs)


def constant_delay_agent(delay: int, **kwargs) -> DelayedObservation:
    """The constant-delay MDP with Δ = ``delay`` (the paper's BPQL baseline)."""
    return DelayedObservation(ConstantDelay(delay), "conservative", max_delay=delay, **kwargs)


def normal_agent(delay: DelayProcess, **kwargs) -> DelayedObservation:
    """Uses states in generation order, at most one new state a step (Definition 1)."""
    return DelayedObservation(delay, "normal", **kwargs)


def latest_agent(delay: DelayProcess, **kwargs) -> DelayedObservation:
    """Uses the most recently generated state that has arrived (DC/AC's rule)."""
    return DelayedObservation(delay, "latest", **kwargs)
