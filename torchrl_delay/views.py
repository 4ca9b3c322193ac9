"""The views of the delays an agent can take, as one table (`VIEWS`).

A *view* is how an agent uses delayed states: which state it sees at step t, and what the
transform that gives it writes. Each entry of `VIEWS` says what the view writes (the keys an
actor or a critic may read), the transform it builds on a delay process, the Δ that transform
uses, and the rule a live link runs for it (None: it cannot act across a link). An agent's config
names its view in ``algo.view``; an agent declares the views and keys it accepts
([`AlgoConfig`][torchrl_delay.learners.base.AlgoConfig]). Nothing outside this table compares a
view's name.

=================  ==============================================================  =========
view               the state used at step t                                        link rule
=================  ==============================================================  =========
``none``           s_t, no delay at all                                            none
``normal``         in generation order, one new state a step (Definition 1)        normal
``latest``         the newest arrived state                                        latest
``freeze``         the newest while x_t holds at most ``freeze_length`` actions    none
                   (Appendix A.1)
``conservative``   s_{t-Δ}, Δ = Δmax (or ``max_delay_quantile``'s quantile,        conservative
                   Appendix A.2)
``constant``       the constant-delay MDP with Δ = Δmax                            conservative
=================  ==============================================================  =========
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from torchrl_delay.agents import (
    conservative_agent,
    constant_delay_agent,
    latest_agent,
    normal_agent,
)
from torchrl_delay.checks import fail
from torchrl_delay.delays import DelayProcess
from torchrl_delay.transforms import DelayedObservation

__all__ = ["AGED_STATE_KEY", "VIEWS", "View", "view_of"]

#: x_t with its age t - u appended, for policies on a variable-length view (the train
#: recipe appends it with TorchRL's own transforms)
AGED_STATE_KEY = "augmented_state_with_age"
_VARIABLE = ("observation", "augmented_state", AGED_STATE_KEY, "true_observation")
_CONSTANT = ("observation", "augmented_state", "true_observation")


def _conservative_delta(process: DelayProcess, options: Any) -> int:
    quantile = getattr(options, "max_delay_quantile", None)
    return process.max_delay if quantile is None else process.quantile(quantile)


def _conservative(process: DelayProcess, options: Any, check_arrivals: bool
                  ) -> DelayedObservation:
    if getattr(options, "max_delay_quantile", None) is not None:  # the pseudo-maximum
        return conservative_agent(process, max_delay=_conservative_delta(process, options),
                                  late="reuse")
    return conservative_agent(process, check_arrivals=True if check_arrivals else None)


def _latest(process: DelayProcess, options: Any, check_arrivals: bool) -> DelayedObservation:
    info = tuple(getattr(options, "view_info", ()))
    return latest_agent(process, **({"info": info} if info else {}))


@dataclass(frozen=True)
class View:
    """One way of using delayed states.

    Attributes:
        name: what ``algo.view`` calls it.
        keys: the entries it writes, which an actor or a critic may read.
        transform: ``(process, options, check_arrivals) -> DelayedObservation``; ``options``
            is the agent's config (``freeze_length``, ``max_delay_quantile``, ``view_info``);
            None for the delay-free view.
        delta: ``(process, options) -> Δ``, the delay the transform uses (its Δ or D).
        link_rule: the rule a live link runs for this view; None: it cannot act across one.
        options: the agent's fields the view reads (``freeze_length``,
            ``max_delay_quantile``); any other of them must be null.
        required: those of ``options`` that must be set.
    """

    name: str
    keys: tuple[str, ...]
    transform: Callable[[DelayProcess, Any, bool], DelayedObservation] | None
    delta: Callable[[DelayProcess, Any], int]
    link_rule: str | None
    options: tuple[str, ...] = ()
    required: tuple[str, ...] = ()

    @property
    def delayed(self) -> bool:
        """Whether the view delays anything (every view but ``none``)."""
        return self.transform is not None

    def build(self, process: DelayProcess | None, options: Any,
              check_arrivals: bool = False) -> DelayedObservation | None:
        """The view's transform on ``process`` (None for the delay-free view)."""
        if self.transform is None or process is None:
            return None
        return self.transform(process, options, check_arrivals)


#: every view, by its ``algo.view`` name
VIEWS: dict[str, View] = {view.name: view for view in (
    View("none", ("observation",), None, lambda process, options: 0, None),
    View("normal", _VARIABLE, lambda process, options, check: normal_agent(process),
         lambda process, options: process.max_delay, "normal"),
    View("latest", _VARIABLE, _latest, lambda process, options: process.max_delay, "latest"),
    View("freeze", _VARIABLE,
         lambda process, options, check: DelayedObservation(
             process, "freeze", max_delay=options.freeze_length),
         lambda process, options: options.freeze_length, None,
         options=("freeze_length",), required=("freeze_length",)),
    View("conservative", _CONSTANT, _conservative, _conservative_delta, "conservative",
         options=("max_delay_quantile",)),
    View("constant", _CONSTANT,
         lambda process, options, check: constant_delay_agent(process.max_delay),
         lambda process, options: process.max_delay, "conservative"),
)}


def view_of(name: str) -> View:
    """The view ``name`` (``algo.view``); one line naming the allowed views otherwise."""
    if name not in VIEWS:
        fail("algo.view", name, ", ".join(VIEWS))
    return VIEWS[name]
