"""The SAC temperature's loss, in TorchRL's form or in BPQL's code's form.

With H̄ the target entropy and log π(ã | x) the actor's log-density of its own sample,

    "log_alpha" (TorchRL's SACLoss):  L_α = -mean log α · (log π + H̄)
    "alpha"     (BPQL's code):        L_α = -mean α · (log π + H̄)

Both move log α the same way (up while the entropy is below H̄); the second scales the
gradient by α, which Adam's normalisation mostly undoes. Both stop the gradient at log π.
"""

from __future__ import annotations

import torch
from torchrl.objectives import SACLoss

__all__ = ["TEMPERATURE_LOSSES", "SACTemperatureLoss", "TemperatureLossMixin"]

TEMPERATURE_LOSSES = ("log_alpha", "alpha")


def check_temperature_loss(form: str) -> str:
    if form not in TEMPERATURE_LOSSES:
        raise ValueError(
            f"temperature_loss: got {form!r}; allowed: {', '.join(TEMPERATURE_LOSSES)}"
        )
    return form


class TemperatureLossMixin:
    """Gives a SACLoss subclass the choice of temperature loss (``temperature_loss``)."""

    temperature_loss: str = "log_alpha"

    def _alpha_loss(self, log_prob: torch.Tensor) -> torch.Tensor:
        if self.temperature_loss == "log_alpha" or self.target_entropy is None:
            return super()._alpha_loss(log_prob)
        return -self.log_alpha.exp() * (log_prob + self.target_entropy)


class SACTemperatureLoss(TemperatureLossMixin, SACLoss):
    """TorchRL's :class:`~torchrl.objectives.SACLoss`, with ``temperature_loss`` as a keyword
    (``"log_alpha"``, TorchRL's, the default; or ``"alpha"``, BPQL's code's)."""

    def __init__(self, *args, temperature_loss: str = "log_alpha", **kwargs) -> None:
        self.temperature_loss = check_temperature_loss(temperature_loss)
        super().__init__(*args, **kwargs)
