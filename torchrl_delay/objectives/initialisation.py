"""Weight initialisation of a SAC-family loss's networks: PyTorch's default, or orthogonal.

``"orthogonal"`` is BPQL's code's (``utils.weight_init``): every ``nn.Linear`` weight an
orthogonal matrix (gain 1), every bias zero, for the actor and each of the twin critics;
the target critics start as copies. It must be applied to the *loss*, after it is built:
TorchRL's ``SACLoss`` stacks ``num_qvalue_nets`` copies of the critic and resamples each
stacked weight uniformly between the original's minimum and maximum
(``LossModule.convert_to_functional``), which would turn an orthogonal critic into a
uniform one with about twice its scale. So
[`initialise_`][torchrl_delay.objectives.initialisation.initialise_] writes the stacked tensors
themselves, one orthogonal matrix per critic.
"""

from __future__ import annotations

import torch
from torch import nn
from torchrl.objectives import LossModule

__all__ = ["INIT_SCHEMES", "initialise_", "orthogonal_linear_"]

INIT_SCHEMES = ("default", "orthogonal")


def _linear_keys(module: nn.Module) -> list[tuple[str, ...]]:
    return [tuple(name.split(".")) if name else () for name, child in module.named_modules()
            if isinstance(child, nn.Linear)]


def _orthogonal_stack_(weight: torch.Tensor) -> None:
    """An orthogonal matrix in every trailing 2-D slice of ``weight``, independently."""
    matrices = weight.reshape(-1, *weight.shape[-2:])
    for matrix in matrices.unbind(0):  # a handful of stacked critics, once, at start
        nn.init.orthogonal_(matrix)


@torch.no_grad()
def orthogonal_linear_(module: nn.Module) -> nn.Module:
    """Orthogonal weights and zero biases for every ``nn.Linear`` of ``module``."""
    for child in module.modules():
        if isinstance(child, nn.Linear):
            nn.init.orthogonal_(child.weight)
            if child.bias is not None:
                child.bias.zero_()
    return module


def _functional_networks(loss: LossModule) -> list[str]:
    """The networks of ``loss`` whose parameters it holds as ``<name>_params`` (TorchRL's
    ``convert_to_functional``), but the actor: the Q critics, the V critics, then any other,
    by name."""
    names = [key[:-len("_params")] for key in dir(loss) if key.endswith("_network_params")
             and not key.startswith("target_") and key != "actor_network_params"]
    names = [name for name in names if isinstance(getattr(loss, name, None), nn.Module)]
    first = [name for name in ("qvalue_network", "value_network") if name in names]
    return first + sorted(set(names) - set(first))


@torch.no_grad()
def initialise_(loss: LossModule, scheme: str) -> LossModule:
    """Initialises the actor and the (stacked) critics of a loss in place: ``actor_network``
    and every ``<name>_network`` whose parameters it holds (TorchRL's convention), their
    targets copied.

    ``"default"`` leaves PyTorch's initialisation (and TorchRL's resampling of the stacked
    critics) as it is. ``"orthogonal"`` is described in the module docstring; the target
    critics are then copied from the critics, as at any loss's construction.

    Examples:
        >>> import torch
        >>> from torchrl_delay import BPQLLoss, make_actor, make_qvalue
        >>> from torchrl_delay.objectives import initialise_
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> actor = make_actor("augmented_state", 4, StepIndexEnv().action_spec, hidden=(32,))
        >>> loss = BPQLLoss(actor, make_qvalue(["true_observation"], 2, hidden=(32,)))
        >>> initialise_(loss, "orthogonal") is loss  # in place
        True
        >>> first = next(m for m in actor.modules() if isinstance(m, torch.nn.Linear))  # 4 -> 32
        >>> torch.allclose(first.weight.T @ first.weight, torch.eye(4), atol=1e-5)
        True
        >>> bool((first.bias == 0).all())
        True
    """
    if scheme not in INIT_SCHEMES:
        raise ValueError(f"init: got {scheme!r}; allowed: {', '.join(INIT_SCHEMES)}")
    if scheme == "default":
        return loss
    # the actor's parameters are the actor module's own (shared with the acting policy)
    if hasattr(loss, "actor_network"):
        orthogonal_linear_(loss.actor_network)
        target_actor = getattr(loss, "target_actor_network_params", None)
        if target_actor is not None:  # TD3's, DDPG's
            target_actor.data.update_(loss.actor_network_params.data)
    for name in _functional_networks(loss):
        params = getattr(loss, f"{name}_params")
        for key in _linear_keys(getattr(loss, name)):
            _orthogonal_stack_(params.get((*key, "weight")).data)
            bias = params.get((*key, "bias"), None)
            if bias is not None:
                bias.data.zero_()
        target = getattr(loss, f"target_{name}_params", None)
        if target is not None:
            target.data.update_(params.data)
    return loss
