"""VDPO's delayed-policy terms (Wu et al., NeurIPS 2024), as a TorchRL loss.

VDPO learns two policies. The *reference* policy is SAC on the true state s_t, learned from
learner-side data (our causal replay; [`SACFamilyLoss`][torchrl_delay.objectives.SACFamilyLoss] on
``true_observation``). The *delayed* policy
([`BeliefTransformer`][torchrl_delay.belief.BeliefTransformer]) reads x_t = (s_{t-Δ}, a_{t-Δ}, ...,
a_{t-1}) and is trained, in VDPO's variational view, by behaviour cloning of the reference:

    L_rec = mean_i ‖ŝ_i − s_{t-Δ+i+1}‖² / S                   (the belief: reconstruct the states)
    L_KL  = mean_i mean_dims KL(π_δ(· | x_t)_i ‖ π_ref(· | s_{t-Δ+i+1}))

over the Δ tokens i, both Gaussians before the tanh, the reference's without gradient. As
in the authors' ``VDPO.py``, the KL term trains the policy head alone: it reads the tokens
without gradient, so the encoder is the belief's, learned from L_rec only, and a KL burst
leaves the reconstruction untouched. The true states s_{t-Δ+1..t} come from TorchRL's
``CatFrames`` over ``true_observation`` (``true_state_window``); the agent acts with the
delayed policy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule

from torchrl_delay.belief import BeliefTransformer, gaussian_kl
from torchrl_delay.fast_modules import TanhGaussian

__all__ = ["VDPOBeliefLoss"]


class VDPOBeliefLoss(LossModule):
    """The delayed policy's reconstruction and KL terms (``loss_reconstruction``,
    ``loss_kl``), on batches of stored transitions.

    Args:
        belief: the delayed policy's transformer (its parameters are this loss's).
        reference_actor: the reference SAC actor on the true state (read, never trained here).
        kl_weight: the KL term's weight (1 in VDPO).
        kl_every: 1 puts the KL term in every update; k > 1 leaves it out of them and the
            train loop runs k KL-only steps after every k-th update
            ([`kl_terms`][torchrl_delay.objectives.vdpo.VDPOBeliefLoss.kl_terms], VDPO's schedule:
            1000 KL steps every 1000 steps), the same count in bursts.

    Keys ([`set_keys`][torchrl_delay.objectives.bpql.BPQLLoss.set_keys]): ``state`` (s_{t-Δ},
    ``"observation"``), ``history`` (``"action_history"``), ``true_states`` (s_{t-Δ+1..t}
    concatenated, ``"true_state_window"``).
    """

    @dataclass
    class _AcceptedKeys:
        state: NestedKey = "observation"
        history: NestedKey = "action_history"
        true_states: NestedKey = "true_state_window"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, belief: BeliefTransformer, reference_actor: ProbabilisticActor,
                 kl_weight: float = 1.0, kl_every: int = 1) -> None:
        super().__init__()
        if isinstance(kl_every, bool) or not isinstance(kl_every, int) or kl_every < 1:
            raise ValueError(f"kl_every: got {kl_every!r}; allowed: an integer >= 1")
        self.belief, self.kl_weight, self.kl_every = belief, kl_weight, kl_every
        reference = TanhGaussian.from_actor(reference_actor, reference_actor.in_keys[0])
        if reference is None:
            raise ValueError("reference_actor: VDPOBeliefLoss takes the actors make_actor "
                             "builds")
        self.__dict__["_reference"] = reference  # not a submodule: its parameters are SAC's

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return [keys.state, keys.history, keys.true_states]

    @property
    def out_keys(self) -> list[str]:
        return ["loss_reconstruction", "loss_kl", "reconstruction_error"]

    @property
    def periodic_every(self) -> int:
        """Every how many updates the train loop runs a burst of
        [`kl_terms`][torchrl_delay.objectives.vdpo.VDPOBeliefLoss.kl_terms] (0: never, the KL term
        is in every update)."""
        return self.kl_every if self.kl_every > 1 else 0

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = self._terms(tensordict)
        if self.kl_every > 1:
            del out["loss_kl"]
        return out

    def kl_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_kl`` alone: one step of a KL burst."""
        return self._terms(tensordict).select("loss_kl")

    def _terms(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        state = tensordict.get(keys.state)
        history = tensordict.get(keys.history).to(state.dtype)
        tokens = self.belief.tokens(state, history)
        reconstructed = self.belief.decoder(tokens)
        loc, scale = self.belief.head(tokens.detach())  # the KL trains the head only
        true_states = tensordict.get(keys.true_states).unflatten(
            -1, (self.belief.length, state.shape[-1]))
        squared = (reconstructed - true_states).pow(2).mean(-1)
        with torch.no_grad():
            ref_loc, ref_scale = self._reference.params_module(true_states)
        kl = gaussian_kl(loc, scale, ref_loc, ref_scale).mean(-1)
        return TensorDict({"loss_reconstruction": squared.mean(),
                           "loss_kl": self.kl_weight * kl.mean(),
                           "reconstruction_error": squared.detach().mean().sqrt()},
                          batch_size=[])
