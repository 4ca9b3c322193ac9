"""The SAC family's agents: SAC on any view (the normal, conservative and delay-free agents),
BPQL (the beta critic on the original state) and the random policy (no learner)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torchrl.modules import ProbabilisticActor

from torchrl_delay.learners.base import AlgoConfig, Learner, initialised, sac_family_kwargs
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.models import FastTanhActor, make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss, SACFamilyLoss
from torchrl_delay.objectives.seed_stack import SeedStack

__all__ = ["BPQLConfig", "NoLearnerConfig", "SACConfig", "tanh_gaussian_actor",
           "twin_critic_loss"]

#: the SAC family's update orders: BPQL's code's critic-first step (the default), or joint
SAC_UPDATE_ORDERS = ("sequential", "joint")


def tanh_gaussian_actor(context: BuildContext, key: str) -> ProbabilisticActor:
    """A tanh-Gaussian actor on ``key`` ([`make_actor`][torchrl_delay.models.make_actor]), its
    shapes materialised on a real input, on the env's device."""
    env = context.env
    actor = make_actor(key, context.features(key), context.action_spec,
                       list(context.hidden)).to(context.device)
    with torch.no_grad():
        actor(env.fake_tensordict())
    return actor


def twin_critic_loss(context: BuildContext, actor: ProbabilisticActor, critic_key: str,
                     loss_class: type = SACFamilyLoss, **kwargs):
    """A SAC-family loss with twin Q(``critic_key``, a) critics, initialised, with its
    target updater and TD(0) value estimator: (loss, updater)."""
    action_size = context.action_spec.shape[-1]
    critic = make_qvalue([critic_key], context.features(critic_key) + action_size,
                         list(context.hidden)).to(context.device)
    if loss_class is SACFamilyLoss:
        kwargs = {"num_qvalue_nets": 2, "loss_function": "l2", **kwargs}
    loss = loss_class(actor, critic, **kwargs, **sac_family_kwargs(context)).to(context.device)
    updater = initialised(loss, context)  # after the loss: it stacks (and resamples) critics
    loss.make_value_estimator(gamma=context.gamma)
    return loss, updater


@register_learner
@dataclass
class NoLearnerConfig(AlgoConfig):
    """The random policy: uniform actions, no learner (the normalized score's zero)."""

    unstacked: ClassVar[str] = "it has no learner"
    update_orders: ClassVar[tuple[str, ...]] = ("joint", "sequential")  # none is made
    learns: ClassVar[bool] = False

    learner: str = "none"

    def build(self, context: BuildContext) -> None:
        return None


@register_learner
@dataclass
class SACConfig(AlgoConfig):
    """SAC with twin critics, actor and critic both on their keys (TorchRL's ``SACLoss``
    with the SAC family's temperature and update choices)."""

    seed_stack: ClassVar[type | None] = SeedStack
    update_orders: ClassVar[tuple[str, ...]] = SAC_UPDATE_ORDERS

    learner: str = "sac"

    def build(self, context: BuildContext) -> Learner:
        actor = tanh_gaussian_actor(context, self.actor_key)
        loss, updater = twin_critic_loss(context, actor, self.critic_key)
        return Learner(actor, FastTanhActor(actor), loss, updater=updater)


@register_learner
@dataclass
class BPQLConfig(AlgoConfig):
    """BPQL: the actor on x_t (``actor_key``), the beta critic Q(s, a) on the original
    state (``critic_key``), [`BPQLLoss`][torchrl_delay.objectives.BPQLLoss]."""

    seed_stack: ClassVar[type | None] = SeedStack
    update_orders: ClassVar[tuple[str, ...]] = SAC_UPDATE_ORDERS

    learner: str = "bpql"

    def build(self, context: BuildContext) -> Learner:
        actor = tanh_gaussian_actor(context, self.actor_key)
        loss, updater = twin_critic_loss(context, actor, self.critic_key, BPQLLoss,
                                         augmented_state_key=self.actor_key,
                                         state_key=self.critic_key)
        return Learner(actor, FastTanhActor(actor), loss, updater=updater)
