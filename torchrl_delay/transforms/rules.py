"""Usage rules: which arrived state an agent feeds its policy at step t.

Each rule is a pure function of the per-environment queue (arrival steps in a ring indexed by
generation step mod ``window``), the current step t and the previously used index u_{t-1}.
It returns the used index u_t (-1 while nothing is usable) and the per-environment events
that the transform counts. All of it is vectorised over the batch: no loop over environments
and none over the queue.

- :class:`ConservativeRule` (paper Section 3.1): u_t = t - Δ for t >= Δ. A state that has
  not arrived by then is *late*: raise, or reuse the last used state (Appendix A.2).
- :class:`NormalRule` (paper Definition 1, eq. 8): states are used in generation order, at
  most one new state a step: u_t = u_{t-1} + 1 if s_{u_{t-1}+1} has arrived, else u_{t-1}.
- :class:`LatestRule` (as DC/AC's code): the most recently generated state that has arrived.
  States it jumps over are *skipped* and counted.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from torchrl_delay.delays import check_non_negative_int

__all__ = [
    "ConservativeRule",
    "LateStateError",
    "LatestRule",
    "NormalRule",
    "RuleStep",
    "UsageRule",
    "make_rule",
]

LATE_POLICIES = ("raise", "reuse")


class LateStateError(RuntimeError):
    """A state was due (t - Δ) but had not arrived, and the rule was told to raise."""


@dataclass
class RuleStep:
    """What a rule decided at one step, per environment (all shape (B,))."""

    used: torch.Tensor  # int64 generation index of the used state, -1 if none
    decided: torch.Tensor  # int64: every state up to this index was used, late or skipped
    late: torch.Tensor | None = None  # bool: the due state had not arrived (conservative)
    skipped: torch.Tensor | None = None  # int64: states jumped over this step (latest)


class UsageRule(ABC):
    """Chooses u_t from the arrival ring. ``window`` ring slots hold s_{t-window+1}..s_t."""

    name: str

    @abstractmethod
    def history_length(self, process_max_delay: int) -> int:
        """How many past actions the augmented state carries."""

    @abstractmethod
    def window(self, process_max_delay: int) -> int:
        """Ring slots the rule needs: it reads s_{t-k} for k < window."""

    @abstractmethod
    def step(
        self, step: torch.Tensor, used: torch.Tensor, arrival: torch.Tensor, rows: torch.Tensor
    ) -> RuleStep:
        """Decides u_t. ``arrival`` is (B, window) int64, ``rows`` is arange(B)."""

    @property
    def reuses_late_states(self) -> bool:
        return False


class ConservativeRule(UsageRule):
    """Uses s_{t-Δ} at every step t >= Δ (the constant-delay surrogate, Proposition 3.1).

    Args:
        max_delay: the agent's Δ (Δmax, or a pseudo-maximum below the process's maximum).
        late: what to do when s_{t-Δ} has not arrived at t: ``"raise"`` a
            :class:`LateStateError`, or ``"reuse"`` the state used at t - 1.
    """

    name = "conservative"

    def __init__(self, max_delay: int, late: str = "raise"):
        self.max_delay = check_non_negative_int(max_delay, "max_delay")
        if late not in LATE_POLICIES:
            raise ValueError(f"late must be one of {LATE_POLICIES}; got {late!r}")
        self.late = late

    def history_length(self, process_max_delay: int) -> int:
        return self.max_delay

    def window(self, process_max_delay: int) -> int:
        return self.max_delay + 1

    @property
    def reuses_late_states(self) -> bool:
        return self.late == "reuse"

    def step(self, step, used, arrival, rows):
        due_index = step - self.max_delay
        due = due_index >= 0
        arrived = arrival[rows, due_index % arrival.shape[1]] <= step
        late = due & ~arrived
        if self.late == "raise":
            if bool(late.any()):
                env = int(torch.nonzero(late)[0])
                raise LateStateError(
                    f"state s_{int(due_index[env])} of environment {env} had not arrived at step "
                    f"{int(step[env])} (max_delay={self.max_delay}): the delay process exceeds "
                    "the agent's max_delay. Pass late='reuse' to reuse the last used state, or "
                    "raise max_delay."
                )
            new_used = torch.where(due, due_index, -1)
        else:
            new_used = torch.where(due & arrived, due_index, torch.where(due, used, -1))
        return RuleStep(used=new_used, decided=torch.where(due, due_index, -1), late=late)

    def __repr__(self) -> str:
        return f"ConservativeRule(max_delay={self.max_delay}, late={self.late!r})"


class NormalRule(UsageRule):
    """In generation order, at most one new state a step (paper Definition 1, eq. 8).

    Its age t - u never exceeds the process's maximum delay, so the ring and the padded action
    history are sized by that maximum.
    """

    name = "normal"

    def history_length(self, process_max_delay: int) -> int:
        return process_max_delay

    def window(self, process_max_delay: int) -> int:
        return process_max_delay + 1

    def step(self, step, used, arrival, rows):
        candidate = used + 1
        arrived = arrival[rows, candidate % arrival.shape[1]] <= step
        advance = (candidate <= step) & arrived
        new_used = used + advance.long()
        return RuleStep(used=new_used, decided=new_used)

    def __repr__(self) -> str:
        return "NormalRule()"


class LatestRule(UsageRule):
    """The most recently generated state that has arrived (as DC/AC's implementation)."""

    name = "latest"

    def history_length(self, process_max_delay: int) -> int:
        return process_max_delay

    def window(self, process_max_delay: int) -> int:
        return process_max_delay + 1

    def step(self, step, used, arrival, rows):
        window = arrival.shape[1]
        slots = torch.arange(window, device=step.device)
        # Slot j holds the generation index n = t - ((t - j) mod window); stale slots (from
        # before the episode) carry an arrival step beyond any t, so they never count.
        generation = step[:, None] - (step[:, None] - slots) % window
        arrived = arrival <= step[:, None]
        newest = torch.where(arrived, generation, -1).amax(dim=1)
        new_used = torch.maximum(newest, used)
        skipped = torch.where(new_used > used, new_used - used - 1, 0)
        return RuleStep(used=new_used, decided=new_used, skipped=skipped)

    def __repr__(self) -> str:
        return "LatestRule()"


RULES = ("conservative", "normal", "latest")


def make_rule(rule: str | UsageRule, max_delay: int | None, late: str = "raise") -> UsageRule:
    """Builds a rule from its name (``"conservative"``, ``"normal"``, ``"latest"``)."""
    if isinstance(rule, UsageRule):
        return rule
    if rule == "conservative":
        if max_delay is None:
            raise ValueError("max_delay is required for rule='conservative'")
        return ConservativeRule(max_delay, late=late)
    if rule == "normal":
        return NormalRule()
    if rule == "latest":
        return LatestRule()
    raise ValueError(f"rule must be one of {RULES} or a UsageRule; got {rule!r}")
