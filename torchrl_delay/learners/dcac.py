"""DC/AC, the Delay-Correcting Actor-Critic: x_t of the latest view as one vector, twin
state-value critics, and the value target of partial trajectory resampling over
sub-trajectories of Δmax steps ([`DCACLoss`][torchrl_delay.objectives.DCACLoss])."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_delay._torchrl import UniformStartSliceSampler
from torchrl_delay.checks import check_choice, fail
from torchrl_delay.learners.base import (
    DCAC_STATE_KEY,
    AlgoConfig,
    Learner,
    features,
    initialised,
    sac_family_kwargs,
    transforms_of,
)
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.learners.sac import tanh_gaussian_actor
from torchrl_delay.models import FastTanhActor, make_value
from torchrl_delay.objectives import DCACLoss
from torchrl_delay.objectives.dcac_stack import DCACSeedStack
from torchrl_delay.transforms import ArrivedReward, DelayedStateVector

if TYPE_CHECKING:
    from torchrl_delay.training.config import TrainConfig

__all__ = ["DCAC_TARGETS", "DCACConfig"]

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

    learner: ClassVar[str] = "dcac"
    seed_stack: ClassVar[type | None] = DCACSeedStack
    unlinked: ClassVar[str | None] = ("it reads the rewards delivered with each state, which a "
                                      "link does not deliver yet")
    view_info: ClassVar[tuple[str, ...]] = ("warmup", "return")

    dcac_target: str = "paper"

    def check(self) -> None:
        if (self.view != "latest" or self.actor_key != DCAC_STATE_KEY
                or self.critic_key != DCAC_STATE_KEY):
            fail("algo.loss", "dcac", f"with view latest and actor_key = critic_key = "
                 f"{DCAC_STATE_KEY} (DC/AC's x_t)")
        check_choice("algo.dcac_target", self.dcac_target, DCAC_TARGETS)

    def check_train(self, train: TrainConfig) -> None:
        if float(train.delay.process().pmf()[0]) > 0:
            fail("delay", train.delay.name, "delays of at least 1 step for algo.loss dcac: a "
                 "state seen at no delay depends on the action DC/AC resamples, and its "
                 "environment assumes one step of action delay (e.g. delay.low=1)")

    def add_transforms(self, env: TransformedEnv, max_delay: int) -> None:
        """The rewards that arrive with the states, and x_t as one vector."""
        env.append_transform(ArrivedReward())
        env.append_transform(DelayedStateVector(out_key=self.actor_key))

    def replay_buffer(self, train: TrainConfig, device: torch.device) -> TensorDictReplayBuffer:
        """Batches of (batch_size, Δmax) sub-trajectories: slices of one episode, starting
        at a uniformly drawn stored transition and cut short (``("collector", "mask")``)
        where the episode, or what has been stored of it, ends first."""
        length = max(train.delay.max_delay, 1)
        sampler = UniformStartSliceSampler(slice_len=length, end_key=("next", "done"),
                                           strict_length=False, span=(False, True),
                                           output_layout="batch_time")
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(train.buffer_size, device=device), sampler=sampler,
            batch_size=train.batch_size * length)

    def build(self, train: TrainConfig, env: EnvBase) -> Learner:
        actor = tanh_gaussian_actor(train, env, self.actor_key)
        (layout,) = [t.layout for t in transforms_of(env) if isinstance(t, DelayedStateVector)]
        value = make_value(self.critic_key, features(env, self.critic_key),
                           list(train.hidden)).to(env.device)
        loss = DCACLoss(actor, value, layout, target=self.dcac_target, gamma=train.gamma,
                        **sac_family_kwargs(train, env)).to(env.device)
        return Learner(actor, FastTanhActor(actor), loss, updater=initialised(loss, train))
