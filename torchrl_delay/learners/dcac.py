"""DC/AC, the Delay-Correcting Actor-Critic: x_t of the latest view as one vector, twin
state-value critics, and the value target of partial trajectory resampling over
sub-trajectories of Δmax steps ([`DCACLoss`][torchrl_delay.objectives.DCACLoss])."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import TransformedEnv

from torchrl_delay._torchrl import UniformStartSliceSampler
from torchrl_delay.checks import check_choice, fail
from torchrl_delay.delays import DelayProcess
from torchrl_delay.learners.base import AlgoConfig, Learner, initialised, sac_family_kwargs
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.learners.sac import SAC_UPDATE_ORDERS, tanh_gaussian_actor
from torchrl_delay.models import FastTanhActor, make_value
from torchrl_delay.objectives import DCACLoss
from torchrl_delay.objectives.dcac_stack import DCACSeedStack
from torchrl_delay.transforms import ArrivedReward, DelayedStateVector
from torchrl_delay.transforms._common import transforms_of

__all__ = ["DCAC_STATE_KEY", "DCAC_TARGETS", "DCACConfig"]

#: DC/AC's x_t: the latest state, the whole action buffer, the age one-hot
DCAC_STATE_KEY = "delayed_state"

#: DC/AC's value targets (``algo.dcac_target``)
DCAC_TARGETS = ("paper", "rlrd")


@register_learner
@dataclass
class DCACConfig(AlgoConfig):
    """DC/AC (view ``latest``, actor and critic on ``delayed_state``).

    Attributes:
        dcac_target: the value target: ``"paper"`` (its paper's equations) or ``"rlrd"``
            (the recursion of the authors' code; see
            [`torchrl_delay.objectives.dcac`][torchrl_delay.objectives.dcac]).
    """

    seed_stack: ClassVar[type | None] = DCACSeedStack
    unlinked: ClassVar[str | None] = ("it reads the rewards delivered with each state, which a "
                                      "link does not deliver yet")
    view_info: ClassVar[tuple[str, ...]] = ("warmup", "return")
    update_orders: ClassVar[tuple[str, ...]] = SAC_UPDATE_ORDERS
    views: ClassVar[tuple[str, ...]] = ("latest",)
    actor_keys: ClassVar[tuple[str, ...]] = (DCAC_STATE_KEY,)
    critic_keys: ClassVar[tuple[str, ...]] = (DCAC_STATE_KEY,)
    added_keys: ClassVar[tuple[str, ...]] = (DCAC_STATE_KEY,)

    learner: str = "dcac"
    dcac_target: str = "paper"

    def check(self) -> None:
        check_choice("algo.dcac_target", self.dcac_target, DCAC_TARGETS)

    def check_delay(self, delay: DelayProcess | None) -> None:
        if delay is not None and float(delay.pmf()[0]) > 0:
            fail("delay", f"{type(delay).__name__} with P(d = 0) > 0", "delays of at least 1 "
                 "step for algo.learner dcac: a state seen at no delay depends on the action "
                 "DC/AC resamples, and its environment assumes one step of action delay "
                 "(e.g. delay.low=1)")

    def add_transforms(self, env: TransformedEnv, max_delay: int) -> None:
        """The rewards that arrive with the states, and x_t as one vector."""
        env.append_transform(ArrivedReward())
        env.append_transform(DelayedStateVector(out_key=self.actor_key))

    def replay_buffer(self, context: BuildContext) -> TensorDictReplayBuffer:
        """Batches of (batch_size, Δmax) sub-trajectories: slices of one episode, starting
        at a uniformly drawn stored transition and cut short (``("collector", "mask")``)
        where the episode, or what has been stored of it, ends first."""
        length = max(context.max_delay, 1)
        sampler = UniformStartSliceSampler(slice_len=length, end_key=("next", "done"),
                                           strict_length=False, span=(False, True),
                                           output_layout="batch_time")
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(context.buffer_size, device=context.device),
            sampler=sampler, batch_size=context.batch_size * length)

    def build(self, context: BuildContext) -> Learner:
        actor = tanh_gaussian_actor(context, self.actor_key)
        (layout,) = [t.layout for t in transforms_of(context.env)
                     if isinstance(t, DelayedStateVector)]
        value = make_value(self.critic_key, context.features(self.critic_key),
                           list(context.hidden)).to(context.device)
        loss = DCACLoss(actor, value, layout, target=self.dcac_target, gamma=context.gamma,
                        **sac_family_kwargs(context)).to(context.device)
        return Learner(actor, FastTanhActor(actor), loss, updater=initialised(loss, context))
