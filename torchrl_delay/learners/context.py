"""What an agent's ``build`` reads: the env it acts in, the delay bound, the device and the
learner choices of the run ([`BuildContext`][torchrl_delay.learners.context.BuildContext]).

The train recipe makes one from its config
([`TrainConfig.build_context`][torchrl_delay.training.config.TrainConfig.build_context]); a user's
own script can make one by hand. The agents never read the train config itself, so the learners
sit below the training code and import nothing from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchrl.envs import EnvBase

__all__ = ["BuildContext"]


@dataclass(frozen=True)
class BuildContext:
    """The env an agent's networks are sized on and the choices its losses take.

    Attributes:
        env: the env the agent acts in, with every transform appended (its specs size the
            networks; its device is where they live).
        max_delay: Δmax of the delay process (0 without delays): the conservative agent's Δ,
            DC/AC's sub-trajectory length.
        hidden: the hidden layer widths of every network.
        gamma: the discount γ.
        tau: the soft target update's rate (target <- (1 - τ) target + τ online).
        lr: Adam's learning rate.
        init: the networks' initialisation (``"orthogonal"`` or ``"default"``).
        alpha_init: the SAC family's initial temperature α₀.
        fixed_alpha: whether α stays α₀.
        temperature_loss: ``"alpha"`` (-α (log π + H̄)) or ``"log_alpha"`` (-log α (...)).
        update_order: ``"sequential"`` (the critic's step, then the actor's) or ``"joint"``.
        batch_size: transitions per update.
        buffer_size: the replay buffer's capacity, in transitions.
    """

    env: EnvBase
    max_delay: int = 0
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3.0e-4
    init: str = "orthogonal"
    alpha_init: float = 1.0
    fixed_alpha: bool = False
    temperature_loss: str = "alpha"
    update_order: str = "joint"
    batch_size: int = 256
    buffer_size: int = 1_000_000

    @property
    def device(self) -> torch.device:
        """Where the networks, the losses and the replay live (the env's device)."""
        return torch.device(self.env.device) if self.env.device is not None else torch.device(
            "cpu")

    @property
    def action_spec(self):
        """The env's action spec (its shape and bounds)."""
        return self.env.full_action_spec[self.env.action_key]

    def features(self, key: str) -> int:
        """The size of the env's observation entry ``key``."""
        return self.env.observation_spec[key].shape[-1]
