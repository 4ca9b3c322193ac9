"""Usage rules: which arrived state an agent feeds its policy at step t.

The transform keeps its queue in a ring indexed by a *tick* that all environments of a batch
share (one tick per ``env.step``). Environment i's episode started at tick ``start[i]``, so its
state s_n was generated at tick start[i] + n and sits in slot (start[i] + n) mod window. A rule
maps (tick, per-environment starts, previously used ticks, arrival ticks) to the tick of the
state it uses now. Vectorised over the batch: no loop over environments, none over the queue.

- [`ConservativeRule`][torchrl_delay.transforms.rules.ConservativeRule] (paper Section 3.1): uses
  s_{t-Δ} for t >= Δ. Every environment uses the state of tick - Δ, so the read is one slice of the
  ring: O(1) and no gather. A state that has not arrived by then is *late*: raise, or reuse the last
  used state (Appendix A.2).
- [`NormalRule`][torchrl_delay.transforms.rules.NormalRule] (paper Definition 1, eq. 8): states are
  used in generation order, at most one new state a step: u_t = u_{t-1} + 1 if s_{u_{t-1}+1} has
  arrived, else u_{t-1}.
- [`LatestRule`][torchrl_delay.transforms.rules.LatestRule] (as DC/AC's code): the most recently
  generated state that has arrived. States it jumps over are *skipped* and counted.
- [`FreezeRule`][torchrl_delay.transforms.rules.FreezeRule] (paper Appendix A.1, after Katsikopoulos
  and Engelbrecht 2003): the latest rule while the augmented state fits its maximum length;
  otherwise it *freezes* (no state is usable, so the transform executes the no-op) until a timely
  state arrives, then restarts from it. Frozen steps are counted.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from torchrl_delay.delays import check_non_negative_int

__all__ = [
    "LATE_POLICIES",
    "RULES",
    "ConservativeRule",
    "FreezeRule",
    "LateStateError",
    "LatestRule",
    "NormalRule",
    "RuleStep",
    "UsageRule",
    "make_rule",
    "per_env",
]

LATE_POLICIES = ("raise", "reuse")
RULES = ("conservative", "normal", "latest", "freeze")


def per_env(ticks: int | torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A tick shared by the batch (a Python int) as an int64 tensor shaped like ``like``."""
    return ticks if isinstance(ticks, torch.Tensor) else torch.full_like(like, ticks)


class LateStateError(RuntimeError):
    """A state was due (t - Δ) but had not arrived, and the rule was told to raise.

    Examples:
        A trace whose every third state is 3 steps late, against an agent that waits Δ = 1:

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import DelayedObservation, LateStateError, TraceDelay
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> transform = DelayedObservation(TraceDelay([0, 0, 3]), max_delay=1)  # late="raise"
        >>> try:
        ...     TransformedEnv(StepIndexEnv(), transform).rollout(8)
        ... except LateStateError as error:
        ...     print(error)
        state s_2 of environment 0 had not arrived at step 3 (max_delay=1): ...
    """


@dataclass
class RuleStep:
    """What a rule decided at one tick.

    ``used`` is the tick of the used state: a Python int when every environment uses the
    same tick (the conservative rule), else an int64 tensor of shape (B,). ``no_state`` marks
    environments with nothing usable (``None``: none of them). ``decided`` is the tick up to
    which every generated state was used, late or skipped.
    """

    used: int | torch.Tensor
    decided: int | torch.Tensor
    no_state: torch.Tensor | None = None
    late: torch.Tensor | None = None  # bool (B,): the due state had not arrived
    reused: torch.Tensor | None = None  # bool (B,): the last used state is used again
    skipped: torch.Tensor | None = None  # int64 (B,): states jumped over this tick
    frozen: torch.Tensor | None = None  # bool (B,): the freeze rule takes no action now


class UsageRule(ABC):
    """Chooses the used state from the arrival ring (``window`` slots, ticks mod window).

    Examples:
        A transform takes a rule by name or as an object; each rule sizes the action
        history and the arrival ring from the process's maximum delay (here 5):

        >>> from torchrl_delay import ConservativeRule, DelayedObservation, LatestRule
        >>> from torchrl_delay import NormalRule, UniformDelay
        >>> from torchrl_delay.transforms import UsageRule
        >>> rules = [ConservativeRule(max_delay=2), NormalRule(), LatestRule()]
        >>> all(isinstance(rule, UsageRule) for rule in rules)
        True
        >>> [(rule.name, rule.history_length(5), rule.window(5)) for rule in rules]
        [('conservative', 2, 3), ('normal', 5, 6), ('latest', 5, 6)]
        >>> DelayedObservation(UniformDelay(0, 5), rule=NormalRule()).history_length
        5
    """

    name: str

    @abstractmethod
    def history_length(self, process_max_delay: int) -> int:
        """How many past actions the augmented state carries."""

    @abstractmethod
    def window(self, process_max_delay: int) -> int:
        """Ring slots the rule needs: it reads states at most window - 1 ticks old."""

    @abstractmethod
    def step(
        self,
        tick: int,
        start: torch.Tensor,
        latest_start: int,
        used: int | torch.Tensor,
        arrival: torch.Tensor,
    ) -> RuleStep:
        """Decides the used tick. ``arrival`` is (window, B) int64 arrival ticks, slot-major."""


class ConservativeRule(UsageRule):
    """Uses s_{t-Δ} at every step t >= Δ (the constant-delay surrogate, Proposition 3.1).

    Args:
        max_delay: the agent's Δ (Δmax, or a pseudo-maximum below the process's maximum).
        late: what to do when s_{t-Δ} has not arrived at t: ``"raise"`` a
            [`LateStateError`][torchrl_delay.transforms.rules.LateStateError], or ``"reuse"`` the
            state used at t - 1.
        check_arrivals: compare arrival ticks at all. The transform turns it off when the
            delay process can never exceed Δ, since then no state can be late.

    Examples:
        A pseudo-maximum Δ = 1 below a trace whose every third state is 3 steps late: each
        late state is replaced by the state used the step before, and counted:

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import ConservativeRule, DelayedObservation, TraceDelay
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> rule = ConservativeRule(max_delay=1, late="reuse")
        >>> transform = DelayedObservation(TraceDelay([0, 0, 3]), rule=rule)  # s_2, s_5 late
        >>> data = TransformedEnv(StepIndexEnv(), transform).rollout(8)
        >>> data["observation"].flatten().tolist()  # s_{t-1}, but s_1 at t = 3, s_4 at t = 6
        [0.0, 0.0, 1.0, 1.0, 3.0, 4.0, 4.0, 6.0]
        >>> transform.late_states.tolist()
        [2]
    """

    name = "conservative"

    def __init__(self, max_delay: int, late: str = "raise", check_arrivals: bool = True):
        self.max_delay = check_non_negative_int(max_delay, "max_delay")
        if late not in LATE_POLICIES:
            raise ValueError(f"late must be one of {LATE_POLICIES}; got {late!r}")
        self.late = late
        self.check_arrivals = check_arrivals

    def history_length(self, process_max_delay: int) -> int:
        return self.max_delay

    def window(self, process_max_delay: int) -> int:
        return self.max_delay + 1

    def step(self, tick, start, latest_start, used, arrival):
        due = tick - self.max_delay
        # Environments whose episode started after tick - Δ are still warming up.
        warming = start > due if latest_start > due else None
        if not self.check_arrivals:
            return RuleStep(used=due, decided=due, no_state=warming)
        late = arrival[due % arrival.shape[0]] > tick
        if warming is not None:
            late = late & ~warming
        if self.late == "raise":
            if bool(late.any()):
                env = int(torch.nonzero(late)[0])
                raise LateStateError(
                    f"state s_{due - int(start[env])} of environment {env} had not arrived at "
                    f"step {tick - int(start[env])} (max_delay={self.max_delay}): the delay "
                    "process exceeds the agent's max_delay. Pass late='reuse' to reuse the last "
                    "used state, or raise max_delay."
                )
            return RuleStep(used=due, decided=due, no_state=warming, late=late)
        # Reuse: a late state keeps the previous used tick (if there is none, nothing is usable).
        previous = per_env(used, start)
        used_now = torch.where(late, previous, due)
        no_state = late & (previous < start)
        if warming is not None:
            no_state = no_state | warming
        return RuleStep(used=used_now, decided=due, no_state=no_state, late=late, reused=late)

    def __repr__(self) -> str:
        return f"ConservativeRule(max_delay={self.max_delay}, late={self.late!r})"


class NormalRule(UsageRule):
    """In generation order, at most one new state a step (paper Definition 1, eq. 8).

    Its age t - u never exceeds the process's maximum delay D (the next state s_{u+1} is at
    most D steps late), so the ring and the padded action history are sized by D.

    Examples:
        Under random delays the used state u_t never goes back and moves at most one state
        a step (``delay_used_step`` is u_t):

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import DelayedObservation, NormalRule, UniformDelay
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> transform = DelayedObservation(UniformDelay(0, 3), rule=NormalRule(),
        ...                                info=["warmup", "used_step"], seed=0)
        >>> used = TransformedEnv(StepIndexEnv(), transform).rollout(20)["delay_used_step"]
        >>> set(used.flatten().diff().tolist()) <= {0, 1}
        True
        >>> transform.skipped_states.tolist()  # it never skips a state
        [0]
    """

    name = "normal"

    def history_length(self, process_max_delay: int) -> int:
        return process_max_delay

    def window(self, process_max_delay: int) -> int:
        return process_max_delay + 1

    def step(self, tick, start, latest_start, used, arrival):
        used = per_env(used, start)
        candidate = torch.maximum(used + 1, start)
        arrived = arrival.gather(0, (candidate % arrival.shape[0])[None])[0] <= tick
        advance = arrived & (candidate <= tick)
        used_now = torch.where(advance, candidate, used)
        return RuleStep(used=used_now, decided=used_now, no_state=used_now < start)

    def __repr__(self) -> str:
        return "NormalRule()"


class LatestRule(UsageRule):
    """The most recently generated state that has arrived (as DC/AC's implementation).

    Examples:
        Its used state never goes back, and is never older than the process's maximum
        delay (the states it jumps over are counted in ``skipped_states``):

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import DelayedObservation, LatestRule, UniformDelay
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> transform = DelayedObservation(UniformDelay(0, 3), rule=LatestRule(),
        ...                                info=["warmup", "used_step"], seed=0)
        >>> data = TransformedEnv(StepIndexEnv(), transform).rollout(20)
        >>> bool((data["delay_used_step"].flatten().diff() >= 0).all())
        True
        >>> bool((data["state_age"] <= 3).all())
        True
    """

    name = "latest"

    def history_length(self, process_max_delay: int) -> int:
        return process_max_delay

    def window(self, process_max_delay: int) -> int:
        return process_max_delay + 1

    def step(self, tick, start, latest_start, used, arrival):
        used = per_env(used, start)
        used_now = torch.maximum(_latest_arrived(tick, arrival), used)
        no_state = used_now < start
        skipped = torch.where(no_state, 0, used_now - torch.maximum(used, start - 1) - 1).clamp_min(
            0
        )
        return RuleStep(used=used_now, decided=used_now, no_state=no_state, skipped=skipped)

    def __repr__(self) -> str:
        return "LatestRule()"


def _latest_arrived(tick: int, arrival: torch.Tensor) -> torch.Tensor:
    """Per environment, the newest tick whose state has arrived by ``tick`` (-1: none).

    Slot j holds the state of tick tick - ((tick - j) mod window). A slot from before the
    episode can only give a tick below its start, which the callers discard.
    """
    window = arrival.shape[0]
    slot_tick = tick - (tick - torch.arange(window, device=arrival.device)) % window
    return torch.where(arrival <= tick, slot_tick[:, None], -1).amax(dim=0)


class FreezeRule(UsageRule):
    """The freeze agent (paper Appendix A.1; Katsikopoulos and Engelbrecht 2003).

    It uses the most recent arrived state s_u, as
    [`LatestRule`][torchrl_delay.transforms.rules.LatestRule], while its augmented state (s_u, a_u,
    ..., a_{t-1}) holds at most ``max_length`` actions (age t - u <= ``max_length``). When the age
    would exceed that, it *freezes*: no state is usable, so the transform executes the no-op
    (``warmup_action``), and the step is counted as frozen. It stays frozen until a *timely* state
    arrives, one at most ``timely`` steps old, and restarts from it: x = (s) when ``timely`` is 0.

    Departure from the source, and why: read strictly, a timely state is the current one
    (age 0). Under a delay process that never delivers a state at once (the paper's
    support Λ = {1, ..., Δmax}) the agent would then never restart; ``timely`` defaults to
    the process's minimum delay, the freshest state the channel can deliver. Pass
    ``timely=0`` for the strict reading. With ``max_length`` >= the process's maximum delay
    it never freezes and equals [`LatestRule`][torchrl_delay.transforms.rules.LatestRule].

    Per-environment frozen flags live on the rule (one rule per transform, as the queue).
    """

    name = "freeze"

    def __init__(self, max_length: int, timely: int | None = None):
        self.max_length = check_non_negative_int(max_length, "max_length")
        if timely is not None:
            timely = check_non_negative_int(timely, "timely")
            if timely > self.max_length:
                raise ValueError(
                    f"timely must be <= max_length ({self.max_length}); got {timely}: a "
                    "restart state must fit the augmented state"
                )
        self.timely = timely
        self._frozen: torch.Tensor | None = None

    def bind(self, process_min_delay: int) -> None:
        """Sets the default ``timely`` (the process's minimum delay, capped at max_length)."""
        if self.timely is None:
            self.timely = min(process_min_delay, self.max_length)

    def history_length(self, process_max_delay: int) -> int:
        return self.max_length

    def window(self, process_max_delay: int) -> int:
        return process_max_delay + 1

    def step(self, tick, start, latest_start, used, arrival):
        if self.timely is None:
            raise RuntimeError("FreezeRule: bind(process_min_delay) or pass timely first")
        used = per_env(used, start)
        newest = torch.maximum(_latest_arrived(tick, arrival), used)
        nothing = newest < start
        age = tick - newest
        # No flag carries over into a new episode: at its first step nothing is usable, or
        # s_0 is 0 steps old, and neither freezes.
        was_frozen = self._frozen if self._frozen is not None else torch.zeros_like(nothing)
        frozen = ~nothing & torch.where(was_frozen, age > self.timely, age > self.max_length)
        self._frozen = frozen
        used_now = torch.where(frozen, used, newest)
        skipped = torch.where(
            nothing | frozen, 0, used_now - torch.maximum(used, start - 1) - 1
        ).clamp_min(0)
        return RuleStep(used=used_now, decided=used_now, no_state=nothing | frozen,
                        skipped=skipped, frozen=frozen)

    def __repr__(self) -> str:
        return f"FreezeRule(max_length={self.max_length}, timely={self.timely})"


def make_rule(rule: str | UsageRule, max_delay: int, late: str = "raise") -> UsageRule:
    """Builds a rule from its name (``"conservative"``, ``"normal"``, ``"latest"``,
    ``"freeze"``, whose maximum length is then ``max_delay``)."""
    if isinstance(rule, UsageRule):
        return rule
    if rule == "conservative":
        return ConservativeRule(max_delay, late=late)
    if rule == "normal":
        return NormalRule()
    if rule == "latest":
        return LatestRule()
    if rule == "freeze":
        return FreezeRule(max_delay)
    raise ValueError(f"rule must be one of {RULES} or a UsageRule; got {rule!r}")
