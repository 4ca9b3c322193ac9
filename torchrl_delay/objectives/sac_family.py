"""What the SAC family's losses share here: the temperature loss's form, and the terms split
into the critic's and the actor's, for an update that steps the critic first.

Temperature loss, with H̄ the target entropy and log π(ã | x) the actor's log-density of its
own sample:

    "log_alpha" (TorchRL's SACLoss):  L_α = -mean log α · (log π + H̄)
    "alpha"     (BPQL's code):        L_α = -mean α · (log π + H̄)

Both move log α the same way (up while the entropy is below H̄); the second scales the
gradient by α, which Adam's normalisation mostly undoes. Both stop the gradient at log π.

Split terms:
[`SACFamilyMixin.critic_terms`][torchrl_delay.objectives.sac_family.SACFamilyMixin.critic_terms] is
the critic regression alone (its target draws a' ~ π(· | x_{t+1})),
[`SACFamilyMixin.actor_terms`][torchrl_delay.objectives.sac_family.SACFamilyMixin.actor_terms] the
actor and temperature terms alone (drawing ã ~ π(· | x_t)), each from TorchRL's own
``qvalue_v2_loss`` and ``actor_loss``. Calling them in that order draws the same noise as
``forward`` does; with an optimiser step between them, the actor reads the critic just updated
(BPQL's code's order, ``update_order: sequential``) at no extra cost.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import SACLoss

from torchrl_delay._torchrl import priority_weights, reduce_loss, sac_temperature

__all__ = ["TEMPERATURE_LOSSES", "SACFamilyLoss", "SACFamilyMixin", "check_temperature_loss",
           "temperature_terms"]

TEMPERATURE_LOSSES = ("log_alpha", "alpha")


def temperature_terms(log_alpha: torch.Tensor, shortfall: torch.Tensor, form: str
                      ) -> torch.Tensor:
    """The temperature loss, element by element, before its mean: -log α · (log π + H̄)
    (``form="log_alpha"``) or -α · (log π + H̄) (``"alpha"``), with ``shortfall`` = log π + H̄
    (its gradient stopped here). ``log_alpha`` broadcasts against ``shortfall`` (one α, or one
    per seed with a trailing dimension). Every loss and seed stack of the library takes its
    L_α from here."""
    scale = log_alpha if form == "log_alpha" else log_alpha.exp()
    return -(scale * shortfall.detach())


def check_temperature_loss(form: str) -> str:
    if form not in TEMPERATURE_LOSSES:
        raise ValueError(
            f"temperature_loss: got {form!r}; allowed: {', '.join(TEMPERATURE_LOSSES)}"
        )
    return form


class SACFamilyMixin:
    """For SACLoss subclasses: ``temperature_loss`` and the split critic / actor terms."""

    temperature_loss: str = "log_alpha"

    def _alpha_loss(self, log_prob: torch.Tensor) -> torch.Tensor:
        if self.target_entropy is None:
            return super()._alpha_loss(log_prob)
        return temperature_terms(self.log_alpha, log_prob + self.target_entropy,
                                 self.temperature_loss)

    def critic_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_qvalue`` alone (and the priority, as ``forward`` writes it)."""
        loss_qvalue, metadata = self.qvalue_v2_loss(tensordict)
        tensordict.set(self.tensor_keys.priority, metadata["td_error"])
        return TensorDict({"loss_qvalue": loss_qvalue}, batch_size=[])

    def actor_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_actor`` and ``loss_alpha`` (with ``alpha`` and ``entropy``), on the critic
        as it is now."""
        loss_actor, metadata = self.actor_loss(tensordict)
        log_prob = metadata["log_prob"]
        weights = priority_weights(self, tensordict)
        loss_alpha = reduce_loss(self, self._alpha_loss(log_prob), tensordict, weights)
        return TensorDict({"loss_actor": loss_actor, "loss_alpha": loss_alpha,
                           "alpha": sac_temperature(self), "entropy": -log_prob.detach().mean()},
                          batch_size=[])


class SACFamilyLoss(SACFamilyMixin, SACLoss):
    """TorchRL's `SACLoss` with ``temperature_loss`` as a keyword
    (``"log_alpha"``, TorchRL's, the default; or ``"alpha"``, BPQL's code's) and the split
    terms of [`SACFamilyMixin`][torchrl_delay.objectives.sac_family.SACFamilyMixin].

    Examples:
        SAC on the environment's own observation, with BPQL's code's temperature loss, its
        terms split for a critic-first update:

        >>> from torchrl_delay import make_actor, make_qvalue
        >>> from torchrl_delay.objectives import SACFamilyLoss
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = StepIndexEnv()
        >>> actor = make_actor("observation", 1, env.action_spec, hidden=(16,))
        >>> qvalue = make_qvalue(["observation"], 1 + 1, hidden=(16,))
        >>> loss = SACFamilyLoss(actor, qvalue, temperature_loss="alpha")
        >>> data = env.rollout(6)
        >>> sorted(loss.critic_terms(data).keys())
        ['loss_qvalue']
        >>> sorted(loss.actor_terms(data).keys())
        ['alpha', 'entropy', 'loss_actor', 'loss_alpha']
    """

    def __init__(self, *args, temperature_loss: str = "log_alpha", **kwargs) -> None:
        self.temperature_loss = check_temperature_loss(temperature_loss)
        super().__init__(*args, **kwargs)
