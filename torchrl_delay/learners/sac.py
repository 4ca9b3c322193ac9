"""The SAC family's agents: SAC on any view (the normal, conservative and delay-free agents),
BPQL (the beta critic on the original state) and the random policy (no learner)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import torch
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor

from torchrl_delay.learners.base import (
    AlgoConfig,
    Learner,
    features,
    initialised,
    sac_family_kwargs,
)
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.models import FastTanhActor, make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss, SACFamilyLoss
from torchrl_delay.objectives.seed_stack import SeedStack

if TYPE_CHECKING:
    from torchrl_delay.training.config import TrainConfig

__all__ = ["BPQLConfig", "NoLearnerConfig", "SACConfig", "tanh_gaussian_actor"]


def tanh_gaussian_actor(train: TrainConfig, env: EnvBase, key: str) -> ProbabilisticActor:
    """A tanh-Gaussian actor on ``key`` ([`make_actor`][torchrl_delay.models.make_actor]), its
    shapes materialised on a real input, on the env's device."""
    action_spec = env.full_action_spec[env.action_key]
    actor = make_actor(key, features(env, key), action_spec, list(train.hidden)).to(env.device)
    with torch.no_grad():
        actor(env.fake_tensordict())
    return actor


def twin_critic_loss(train: TrainConfig, env: EnvBase, actor: ProbabilisticActor,
                     critic_key: str, loss_class: type = SACFamilyLoss, **kwargs):
    """A SAC-family loss with twin Q(``critic_key``, a) critics, initialised, with its
    target updater and TD(0) value estimator: (loss, updater)."""
    action_size = env.full_action_spec[env.action_key].shape[-1]
    critic = make_qvalue([critic_key], features(env, critic_key) + action_size,
                         list(train.hidden)).to(env.device)
    if loss_class is SACFamilyLoss:
        kwargs = {"num_qvalue_nets": 2, "loss_function": "l2", **kwargs}
    loss = loss_class(actor, critic, **kwargs, **sac_family_kwargs(train, env)).to(env.device)
    updater = initialised(loss, train)  # after the loss: it stacks (and resamples) the critics
    loss.make_value_estimator(gamma=train.gamma)
    return loss, updater


@register_learner
@dataclass
class NoLearnerConfig(AlgoConfig):
    """The random policy: uniform actions, no learner (the normalized score's zero)."""

    learner: ClassVar[str] = "none"
    unstacked: ClassVar[str] = "it has no learner"

    def build(self, train: TrainConfig, env: EnvBase) -> None:
        return None


@register_learner
@dataclass
class SACConfig(AlgoConfig):
    """SAC with twin critics, actor and critic both on their keys (TorchRL's ``SACLoss``
    with the SAC family's temperature and update choices)."""

    learner: ClassVar[str] = "sac"
    seed_stack: ClassVar[type | None] = SeedStack

    def build(self, train: TrainConfig, env: EnvBase) -> Learner:
        actor = tanh_gaussian_actor(train, env, self.actor_key)
        loss, updater = twin_critic_loss(train, env, actor, self.critic_key)
        return Learner(actor, FastTanhActor(actor), loss, updater=updater)


@register_learner
@dataclass
class BPQLConfig(AlgoConfig):
    """BPQL: the actor on x_t (``actor_key``), the beta critic Q(s, a) on the original
    state (``critic_key``), [`BPQLLoss`][torchrl_delay.objectives.BPQLLoss]."""

    learner: ClassVar[str] = "bpql"
    seed_stack: ClassVar[type | None] = SeedStack

    def build(self, train: TrainConfig, env: EnvBase) -> Learner:
        actor = tanh_gaussian_actor(train, env, self.actor_key)
        loss, updater = twin_critic_loss(train, env, actor, self.critic_key, BPQLLoss,
                                         augmented_state_key=self.actor_key,
                                         state_key=self.critic_key)
        return Learner(actor, FastTanhActor(actor), loss, updater=updater)
