"""TD3 with BPQL's beta critic: an agent written outside torchrl_delay, in one file.

The actor μ(x_t) reads the augmented state x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}); the twin
critics Q(s, a) read the original state, as BPQL's beta critic does (Kim et al., 2023).
The rest is TD3 (Fujimoto et al., 2018): the target y = r + γ (1 - d) min_i Q'_i(s', ã')
with ã' = clip(μ'(x') + clip(ε, -c, c)), ε ~ N(0, σ²), and the actor and the target
networks updated every ``policy_delay``-th update. Under the conservative agent the random
delays become the constant delay Δ = Δmax, so TD3-BPQL runs there unchanged.

The file registers its config class; a config names the file in ``algo.plugin``, and the
train recipe imports it (``configs/algo/conservative_td3_bpql.yaml`` beside this file)::

    python recipes/train.py -cd examples/td3_bpql/configs algo=conservative_td3_bpql \
        delay=uniform env=inverted_pendulum
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, AdditiveGaussianModule, TanhModule
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_delay.plugin import (
    AlgoConfig,
    BuildContext,
    Learner,
    fail,
    initialise_,
    make_qvalue,
    register_learner,
)


class TD3BetaLoss(LossModule):
    """TD3's losses with the actor on ``actor_key`` and the critics on ``critic_key``.

    ``critic_terms`` gives ``loss_qvalue``; ``actor_terms`` gives ``loss_actor`` on every
    ``policy_delay``-th call and nothing on the others (the count is a buffer, so a
    checkpoint keeps it); ``forward`` gives both, as one joint step takes them.
    """

    actor_network: TensorDictModule
    qvalue_network: TensorDictModule
    actor_network_params: TensorDictParams
    qvalue_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    def __init__(self, actor: TensorDictModule, critic: TensorDictModule, *, low: torch.Tensor,
                 high: torch.Tensor, gamma: float, policy_noise: float, noise_clip: float,
                 policy_delay: int) -> None:
        super().__init__()
        self.convert_to_functional(actor, "actor_network", create_target_params=True)
        self.convert_to_functional(critic, "qvalue_network", expand_dim=2,
                                   create_target_params=True)
        self.register_buffer("low", low.clone())
        self.register_buffer("high", high.clone())
        self.register_buffer("actor_calls", torch.zeros((), dtype=torch.long))
        self.gamma, self.policy_noise, self.noise_clip = gamma, policy_noise, noise_clip
        self.policy_delay = policy_delay
        self.actor_key, self.critic_key = actor.in_keys[0], critic.in_keys[0]

    @property
    def in_keys(self) -> list:
        return [self.actor_key, self.critic_key, "action", ("next", self.actor_key),
                ("next", self.critic_key), ("next", "reward"), ("next", "terminated")]

    def _act(self, params: TensorDictBase, state: torch.Tensor) -> torch.Tensor:
        with params.to_module(self.actor_network):
            return self.actor_network(TensorDict({self.actor_key: state},
                                                 state.shape[:-1]))["action"]

    def _q(self, params: TensorDictBase, state: torch.Tensor, action: torch.Tensor
           ) -> torch.Tensor:
        """Q_i(state, action) of both twins, stacked on a leading dimension."""
        values = []
        for twin in params.unbind(0):
            with twin.to_module(self.qvalue_network):
                out = self.qvalue_network(TensorDict({self.critic_key: state, "action": action},
                                                     state.shape[:-1]))
            values.append(out["state_action_value"].squeeze(-1))
        return torch.stack(values)

    def critic_terms(self, batch: TensorDictBase) -> TensorDict:
        with torch.no_grad():
            next_action = self._act(self.target_actor_network_params,
                                    batch["next", self.actor_key])
            noise = (torch.randn_like(next_action) * self.policy_noise).clamp(
                -self.noise_clip, self.noise_clip)
            next_action = torch.max(torch.min(next_action + noise, self.high), self.low)
            next_q = self._q(self.target_qvalue_network_params, batch["next", self.critic_key],
                             next_action).min(0).values
            not_terminal = 1.0 - batch["next", "terminated"].squeeze(-1).float()
            target = batch["next", "reward"].squeeze(-1) + self.gamma * not_terminal * next_q
        q = self._q(self.qvalue_network_params, batch[self.critic_key], batch["action"])
        return TensorDict({"loss_qvalue": (q - target).pow(2).mean(-1).sum()})

    def actor_terms(self, batch: TensorDictBase) -> TensorDict:
        self.actor_calls += 1
        if int(self.actor_calls) % self.policy_delay:
            return TensorDict()
        action = self._act(self.actor_network_params, batch[self.actor_key])
        first_twin = self.qvalue_network_params.detach()[:1]
        q = self._q(first_twin, batch[self.critic_key], action)[0]
        return TensorDict({"loss_actor": -q.mean()})

    def forward(self, batch: TensorDictBase) -> TensorDict:
        return self.actor_terms(batch).update(self.critic_terms(batch))


class DelayedSoftUpdate(SoftUpdate):
    """TD3's target update: a soft update only on the updates where the actor stepped."""

    def __init__(self, loss: TD3BetaLoss, tau: float) -> None:
        super().__init__(loss, tau=tau)
        self.__dict__["td3_loss"] = loss

    def step(self) -> None:
        if int(self.td3_loss.actor_calls) % self.td3_loss.policy_delay == 0:
            super().step()


@register_learner
@dataclass
class TD3BPQLConfig(AlgoConfig):
    """TD3-BPQL: a deterministic actor on ``actor_key`` (x_t), twin critics on
    ``critic_key`` (the original state s).

    Attributes:
        exploration_noise: σ of the Gaussian noise added to the acting policy's action
            (TD3's 0.1, times the action scale).
        policy_noise: σ of the target policy smoothing noise (TD3's 0.2).
        noise_clip: its clipping range c (TD3's 0.5).
        policy_delay: the actor and the targets step every this many updates (TD3's 2).
    """

    #: its losses split their terms (critic_terms, actor_terms): both orders
    update_orders: ClassVar[tuple[str, ...]] = ("sequential", "joint")
    actor_keys: ClassVar[tuple[str, ...]] = ("augmented_state",)  # x_t
    critic_keys: ClassVar[tuple[str, ...]] = ("true_observation",)  # the beta critic's s

    learner: str = "td3_bpql"
    exploration_noise: float = 0.1
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2

    def check(self) -> None:
        for key in ("exploration_noise", "policy_noise", "noise_clip"):
            if getattr(self, key) < 0:
                fail(f"algo.{key}", getattr(self, key), "a number >= 0")
        if self.policy_delay < 1:
            fail("algo.policy_delay", self.policy_delay, "an integer >= 1")

    def build(self, context: BuildContext) -> Learner:
        spec, device = context.action_spec, context.device
        low, high = spec.space.low.to(device), spec.space.high.to(device)
        hidden = list(context.hidden)
        actor = TensorDictSequential(
            TensorDictModule(MLP(in_features=context.features(self.actor_key),
                                 out_features=spec.shape[-1], num_cells=hidden,
                                 activation_class=nn.ReLU),
                             in_keys=[self.actor_key], out_keys=["action_raw"]),
            TanhModule(in_keys=["action_raw"], out_keys=["action"], low=low, high=high),
        ).to(device)
        critic = make_qvalue([self.critic_key],
                             context.features(self.critic_key) + spec.shape[-1], hidden)
        scale = float((high - low).max()) / 2  # the noises are in units of the action range
        loss = TD3BetaLoss(actor, critic.to(device), low=low, high=high, gamma=context.gamma,
                           policy_noise=self.policy_noise * scale,
                           noise_clip=self.noise_clip * scale, policy_delay=self.policy_delay)
        updater = DelayedSoftUpdate(loss, tau=context.tau)  # before the targets are read
        initialise_(loss, context.init)  # copies the actor and the critics into their targets
        policy = TensorDictSequential(
            actor, AdditiveGaussianModule(spec.to(device),
                                          sigma_init=self.exploration_noise * scale,
                                          sigma_end=self.exploration_noise * scale,
                                          annealing_num_steps=1, action_key="action"))
        return Learner(actor, policy, loss, updater=updater)
