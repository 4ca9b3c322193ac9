"""VDPO, Variational Delayed Policy Optimization: a reference SAC on the true state and a
delayed policy, a causal transformer over x_t that reconstructs s_{t-Δ+1..t} and is cloned
from the reference by KL ([`torchrl_delay.objectives.vdpo`][torchrl_delay.objectives.vdpo])."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from torchrl.envs import CatFrames, TransformedEnv

from torchrl_delay.belief import BeliefTransformer, DelayedBeliefPolicy
from torchrl_delay.checks import check_int, fail
from torchrl_delay.learners.base import AlgoConfig, Learner
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.learners.sac import SAC_UPDATE_ORDERS, tanh_gaussian_actor, twin_critic_loss
from torchrl_delay.objectives.vdpo import VDPOBeliefLoss
from torchrl_delay.transforms import DelayedObservation
from torchrl_delay.transforms._common import transforms_of

__all__ = ["TRUE_WINDOW_KEY", "VDPOConfig"]

#: s_{t-Δ+1}, ..., s_t concatenated (VDPO's reconstruction and KL targets)
TRUE_WINDOW_KEY = "true_state_window"


@register_learner
@dataclass
class VDPOConfig(AlgoConfig):
    """VDPO (view ``constant`` or ``conservative``, actor on x_t, reference critic on the
    true state).

    Attributes:
        belief_width, belief_heads, belief_layers, belief_dropout: the delayed policy's
            causal transformer (VDPO's code: 256, 1, 3, 0.1).
        kl_every: the KL schedule: k KL-only steps after every k-th update (VDPO's code:
            1000); 1: the KL term in every update instead.
    """

    unstacked: ClassVar[str] = "its delayed policy is not stacked"
    update_orders: ClassVar[tuple[str, ...]] = SAC_UPDATE_ORDERS
    views: ClassVar[tuple[str, ...]] = ("constant", "conservative")
    actor_keys: ClassVar[tuple[str, ...]] = ("augmented_state",)  # x_t
    critic_keys: ClassVar[tuple[str, ...]] = ("true_observation",)  # the reference SAC

    learner: str = "vdpo"
    belief_width: int = 256
    belief_heads: int = 1
    belief_layers: int = 3
    belief_dropout: float = 0.1
    kl_every: int = 1000

    def check(self) -> None:
        for key in ("belief_width", "belief_heads", "belief_layers", "kl_every"):
            check_int(f"algo.{key}", getattr(self, key), 1)
        if self.belief_width % self.belief_heads:
            fail("algo.belief_width", self.belief_width,
                 f"a multiple of algo.belief_heads ({self.belief_heads})")
        if not 0 <= self.belief_dropout < 1:
            fail("algo.belief_dropout", self.belief_dropout, "a number in [0, 1)")

    def add_transforms(self, env: TransformedEnv, max_delay: int) -> None:
        """The true states s_{t-Δ+1..t}: the belief's targets (learner-side data)."""
        (delayed,) = [t for t in transforms_of(env) if isinstance(t, DelayedObservation)]
        env.append_transform(CatFrames(delayed.max_delay, dim=-1, in_keys=["true_observation"],
                                       out_keys=[TRUE_WINDOW_KEY]))

    def build(self, context: BuildContext) -> Learner:
        """The reference SAC on the true state, the delayed policy and its belief loss."""
        action_spec = context.action_spec
        reference = tanh_gaussian_actor(context, self.critic_key)
        loss, updater = twin_critic_loss(context, reference, self.critic_key)
        (delayed,) = [t for t in transforms_of(context.env) if isinstance(t, DelayedObservation)]
        device = context.device
        belief = BeliefTransformer(context.features(self.critic_key), action_spec.shape[-1],
                                   delayed.max_delay, width=self.belief_width,
                                   heads=self.belief_heads, layers=self.belief_layers,
                                   dropout=self.belief_dropout).to(device)
        belief_loss = VDPOBeliefLoss(belief, reference, kl_every=self.kl_every).to(device)
        policy = DelayedBeliefPolicy(belief, action_spec.space.low.to(device),
                                     action_spec.space.high.to(device))
        return Learner(reference, policy, loss, belief_loss, updater)
