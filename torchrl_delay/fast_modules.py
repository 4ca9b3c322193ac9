"""The update's hot path without its generic machinery, for the modules
[`models`][torchrl_delay.models] builds.

Profiling BPQL's update on this CPU (256x256, batch 256) showed SACLoss's forward at
about three times its arithmetic: ``vmap`` over the stacked twin critics, one
``TanhNormal`` object per call and the TensorDict plumbing around them. Two pieces
replace them when the modules have a known shape, and refuse (return ``None``) when they
do not, so that the caller falls back to SACLoss's generic path:

- `StackedMLP` runs the N stacked critics (the parameters ``convert_to_functional``
  stacks for SAC) as one ``baddbmm`` per layer.
- `TanhGaussian` draws a' = low + (high - low)(tanh(u) + 1)/2, u ~ N(loc, scale),
  and its log-density, with the same random draws and formula as TorchRL's ``TanhNormal``.

Both are checked against the generic path in ``tests/test_bpql_loss.py``.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import TanhNormal

__all__ = ["ConcatInputs", "StackedMLP", "TanhGaussian"]


class ConcatInputs(nn.Module):
    """Runs ``net`` on the concatenation of its inputs (Q(s, a) over [s, a])."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat(inputs, -1))


class StackedMLP:
    """N critics with stacked parameters, evaluated as batched matrix products.

    Supports a TensorDictModule over a `ConcatInputs` whose ``net`` is an
    ``nn.Sequential`` of ``nn.Linear`` layers and parameter-free activations (what
    ``make_qvalue`` builds).
    """

    def __init__(self, layers: list[tuple[tuple[str, ...], tuple[str, ...]] | nn.Module]):
        self.layers = layers

    @classmethod
    def from_module(cls, module: TensorDictModule, prefix: tuple[str, ...] = ("module",)):
        if not isinstance(module.module, ConcatInputs):
            return None
        return cls.from_sequential(module.module.net, (*prefix, "net"))

    @classmethod
    def from_sequential(cls, net: nn.Module, prefix: tuple[str, ...]):
        """The layers of ``net`` (an ``nn.Sequential``), its parameters read at ``prefix``."""
        if not isinstance(net, nn.Sequential):
            return None
        layers: list = []
        for name, child in net.named_children():
            if isinstance(child, nn.Linear) and child.bias is not None:
                base = (*prefix, name)
                layers.append(((*base, "weight"), (*base, "bias")))
            elif not any(True for _ in child.parameters()) and isinstance(
                child, nn.ReLU | nn.Tanh | nn.ELU | nn.LeakyReLU | nn.SiLU
            ):
                layers.append(child)
            else:
                return None
        return cls(layers)

    def __call__(self, params: TensorDictBase, *inputs: torch.Tensor) -> torch.Tensor:
        """Q values of every critic, shape (N, *batch, out)."""
        hidden = torch.cat(inputs, -1)
        batch_shape = hidden.shape[:-1]
        hidden = hidden.reshape(1, -1, hidden.shape[-1])
        for layer in self.layers:
            if isinstance(layer, nn.Module):
                hidden = layer(hidden)
                continue
            weight, bias = params.get(layer[0]), params.get(layer[1])
            if hidden.shape[0] != weight.shape[0]:
                hidden = hidden.expand(weight.shape[0], *hidden.shape[1:])
            hidden = torch.baddbmm(bias.unsqueeze(1), hidden, weight.transpose(1, 2))
        return hidden.reshape(hidden.shape[0], *batch_shape, hidden.shape[-1])

    def grouped(self, params: TensorDictBase, *inputs: torch.Tensor) -> torch.Tensor:
        """K groups of G networks (parameters shaped (K, G, ...), or (K, ...) for G = 1) on
        K inputs (K, *batch, in): each group's networks read that group's input. Shape
        (K, G, *batch, out).

        The seeds × twins of a seed-stacked critic are one ``baddbmm`` per layer.
        """
        hidden = torch.cat(inputs, -1)
        groups, batch_shape = hidden.shape[0], hidden.shape[1:-1]
        hidden = hidden.reshape(groups, 1, -1, hidden.shape[-1])
        members = None
        for layer in self.layers:
            if isinstance(layer, nn.Module):
                hidden = layer(hidden)
                continue
            weight, bias = params.get(layer[0]), params.get(layer[1])
            if weight.dim() == 3:  # one network per group: (K, out, in)
                weight, bias = weight.unsqueeze(1), bias.unsqueeze(1)
            if members is None:
                members = weight.shape[1]
                hidden = hidden.expand(groups, members, *hidden.shape[2:]).reshape(
                    groups * members, *hidden.shape[2:])
            weight = weight.reshape(groups * members, *weight.shape[2:])
            bias = bias.reshape(groups * members, 1, bias.shape[-1])
            hidden = torch.baddbmm(bias, hidden, weight.transpose(1, 2))
        return hidden.reshape(groups, -1, *batch_shape, hidden.shape[-1])


class TanhGaussian:
    """Reparameterised samples and log-densities of a ``TanhNormal`` actor head."""

    def __init__(self, params_module: nn.Module, low: torch.Tensor, high: torch.Tensor):
        self.params_module = params_module
        self.shift = (high + low) / 2
        self.half_range = (high - low) / 2
        self.log_half_range = self.half_range.log()

    @classmethod
    def from_actor(cls, actor, in_key):
        modules = getattr(actor, "module", None)
        if modules is None or len(modules) != 2:
            return None
        net, head = modules[0], modules[-1]
        kwargs = dict(getattr(head, "distribution_kwargs", {}) or {})
        if (
            getattr(head, "distribution_class", None) is not TanhNormal
            or not isinstance(net, TensorDictModule)
            or list(net.in_keys) != [in_key]
            or list(net.out_keys) != ["loc", "scale"]
            or set(kwargs) - {"low", "high", "safe_tanh"}
            or not kwargs.get("safe_tanh", True)
        ):
            return None
        low = torch.as_tensor(kwargs.get("low", -1.0), dtype=torch.float32)
        high = torch.as_tensor(kwargs.get("high", 1.0), dtype=torch.float32)
        return cls(net.module, low, high)

    def mode(self, inputs: torch.Tensor) -> torch.Tensor:
        """TanhNormal's deterministic sample: the squashed location."""
        loc, _ = self.params_module(inputs)
        limit = 1.0 - torch.finfo(loc.dtype).resolution
        return self.shift + self.half_range * loc.tanh().clamp(-limit, limit)

    def sample(
        self, inputs: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, log π(action | inputs)), differentiable in the actor's parameters.

        ``noise`` is the standard-normal draw ε (drawn here when not given)."""
        loc, scale = self.params_module(inputs)
        return self.squash(loc, scale, noise)

    def squash(
        self, loc: torch.Tensor, scale: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The action low + (high - low)(tanh(loc + scale ε) + 1)/2 and its log-density."""
        if noise is None:
            noise = torch.empty_like(loc).normal_()
        pre_tanh = loc + scale * noise
        limit = 1.0 - torch.finfo(pre_tanh.dtype).resolution
        squashed = pre_tanh.tanh().clamp(-limit, limit)
        log_prob = -0.5 * noise.pow(2) - scale.log() - 0.5 * math.log(2 * math.pi)
        log_det = 2 * (math.log(2.0) - pre_tanh - nn.functional.softplus(-2 * pre_tanh))
        log_prob = (log_prob - log_det - self.log_half_range).sum(-1)
        return self.shift + self.half_range * squashed, log_prob
