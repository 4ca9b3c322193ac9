"""Delayed-SAC: SAC on the original state, a dynamics model, and a policy that acts on the
state the model predicts from x_t."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from torchrl.envs import EnvBase

from torchrl_delay.checks import fail
from torchrl_delay.learners.base import AlgoConfig, Learner, features
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.learners.sac import tanh_gaussian_actor, twin_critic_loss
from torchrl_delay.model_based import DynamicsModel, PredictiveActor
from torchrl_delay.objectives import DynamicsLoss

if TYPE_CHECKING:
    from torchrl_delay.training.config import TrainConfig

__all__ = ["DelayedSACConfig"]


@register_learner
@dataclass
class DelayedSACConfig(AlgoConfig):
    """The actor and the critic on the original state (``critic_key``); the acting policy
    rolls the dynamics model over x_t's actions (``actor_key: augmented_state``)."""

    learner: ClassVar[str] = "delayed_sac"
    unstacked: ClassVar[str] = "its dynamics model is not stacked"

    def check(self) -> None:
        if self.actor_key != "augmented_state" or self.view not in ("normal", "conservative"):
            fail("algo.loss", "delayed_sac", "with view normal or conservative and actor_key "
                 "augmented_state (the policy rolls the model over x_t's actions)")

    def build(self, train: TrainConfig, env: EnvBase) -> Learner:
        actor = tanh_gaussian_actor(train, env, self.critic_key)
        loss, updater = twin_critic_loss(train, env, actor, self.critic_key)
        state_size = features(env, self.critic_key)
        action_size = env.full_action_spec[env.action_key].shape[-1]
        model = DynamicsModel(state_size, action_size, list(train.hidden)).to(env.device)
        model_loss = DynamicsLoss(model).to(env.device)
        model_loss.set_keys(state=self.critic_key)
        history = (features(env, "augmented_state") - state_size) // action_size
        policy = PredictiveActor(actor, model, state_size, history,
                                 age_key=None if self.view == "conservative" else "state_age")
        return Learner(actor, policy, loss, model_loss, updater)
