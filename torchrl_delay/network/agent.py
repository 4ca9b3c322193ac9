"""A policy trained in simulation, acting across a live link: the env its run config implies."""

from __future__ import annotations

from typing import Any

from torchrl.envs import TransformedEnv

from torchrl_delay.network.link_env import LinkEnv
from torchrl_delay.network.sockets import Address
from torchrl_delay.training.builders import append_policy_inputs
from torchrl_delay.training.config import TrainConfig

__all__ = ["LINK_VIEWS", "link_env_for", "link_rule"]

#: the views a live link can give (``algo.view``), with the rule each runs
LINK_VIEWS = {"conservative": "conservative", "constant": "conservative", "normal": "normal",
              "latest": "latest"}


def link_rule(train: TrainConfig) -> tuple[str, int]:
    """(rule, its Δ or D) for the run's view and delay config, as the simulated env has them."""
    algo = train.algo
    if algo.view not in LINK_VIEWS:
        raise ValueError(f"algo.view: {algo.view!r} cannot act across a link; allowed: "
                         f"{sorted(LINK_VIEWS)}")
    if algo.unlinked is not None:
        raise ValueError(f"algo.loss: {algo.loss!r} cannot act across a link: "
                         f"{algo.unlinked}; allowed: the other agents")
    max_delay = train.delay.max_delay
    if algo.view == "conservative" and algo.max_delay_quantile is not None:
        max_delay = train.delay.process().quantile(algo.max_delay_quantile)
    return LINK_VIEWS[algo.view], max_delay


def link_env_for(train: TrainConfig, link: Address, **kwargs: Any) -> TransformedEnv:
    """A [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv] giving the policy of a run trained on
    ``train`` the inputs it had in simulation (``kwargs`` go to
    [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv]: clock, period, port, ...)."""
    rule, max_delay = link_rule(train)
    env = TransformedEnv(LinkEnv(train.env.id, link, max_delay, rule, **kwargs))
    return append_policy_inputs(env, train.algo)
