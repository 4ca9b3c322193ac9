"""A policy trained in simulation, acting across a live link: the env its run config implies."""

from __future__ import annotations

from typing import Any

from torchrl.envs import TransformedEnv

from torchrl_delay.network.link_env import LinkEnv
from torchrl_delay.network.sockets import Address
from torchrl_delay.training.builders import append_policy_inputs
from torchrl_delay.training.config import TrainConfig
from torchrl_delay.views import VIEWS

__all__ = ["LINK_VIEWS", "link_env_for", "link_rule"]

#: the views a live link can give (``algo.view``), with the rule each runs
LINK_VIEWS = {name: view.link_rule for name, view in VIEWS.items() if view.link_rule}


def link_rule(train: TrainConfig) -> tuple[str, int]:
    """(rule, its Δ or D) for the run's view and delay config, as the simulated env has them."""
    algo = train.algo
    if algo.view not in LINK_VIEWS:
        raise ValueError(f"algo.view: {algo.view!r} cannot act across a link; allowed: "
                         f"{sorted(LINK_VIEWS)}")
    if algo.unlinked is not None:
        raise ValueError(f"algo.learner: {algo.learner!r} cannot act across a link: "
                         f"{algo.unlinked}; allowed: the other agents")
    view = VIEWS[algo.view]
    return view.link_rule, view.delta(train.delay.process(), algo)


def link_env_for(train: TrainConfig, link: Address, **kwargs: Any) -> TransformedEnv:
    """A [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv] giving the policy of a run trained on
    ``train`` the inputs it had in simulation (``kwargs`` go to
    [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv]: clock, period, port, ...)."""
    rule, max_delay = link_rule(train)
    env = TransformedEnv(LinkEnv(train.env.id, link, max_delay, rule, **kwargs))
    return append_policy_inputs(env, train.algo)
