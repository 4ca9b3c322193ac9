"""Delayed-SAC: SAC on the original state, a dynamics model, and a policy that acts on the
state the model predicts from x_t."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from torchrl_delay.learners.base import AlgoConfig, Learner
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.learners.sac import SAC_UPDATE_ORDERS, tanh_gaussian_actor, twin_critic_loss
from torchrl_delay.model_based import DynamicsModel, PredictiveActor
from torchrl_delay.objectives import DynamicsLoss

__all__ = ["DelayedSACConfig"]


@register_learner
@dataclass
class DelayedSACConfig(AlgoConfig):
    """The actor and the critic on the original state (``critic_key``); the acting policy
    rolls the dynamics model over x_t's actions (``actor_key: augmented_state``)."""

    unstacked: ClassVar[str] = "its dynamics model is not stacked"
    update_orders: ClassVar[tuple[str, ...]] = SAC_UPDATE_ORDERS
    #: the policy rolls the model over x_t's actions: from s_u over the age (normal), or
    #: Δmax steps (conservative)
    views: ClassVar[tuple[str, ...]] = ("normal", "conservative")
    actor_keys: ClassVar[tuple[str, ...]] = ("augmented_state",)

    learner: str = "delayed_sac"

    def build(self, context: BuildContext) -> Learner:
        actor = tanh_gaussian_actor(context, self.critic_key)
        loss, updater = twin_critic_loss(context, actor, self.critic_key)
        state_size = context.features(self.critic_key)
        action_size = context.action_spec.shape[-1]
        model = DynamicsModel(state_size, action_size, list(context.hidden)).to(context.device)
        model_loss = DynamicsLoss(model).to(context.device)
        model_loss.set_keys(state=self.critic_key)
        history = (context.features("augmented_state") - state_size) // action_size
        # the age entry exists where the view's state age varies
        aged = "state_age" in context.env.observation_spec.keys(True)
        policy = PredictiveActor(actor, model, state_size, history,
                                 age_key="state_age" if aged else None)
        return Learner(actor, policy, loss, model_loss, updater)
