"""Pieces both delay transforms need: reset masks, seeded generators, default actions."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Unbounded
from torchrl.envs.transforms import Transform

__all__ = [
    "SeededTransform",
    "action_bounds",
    "action_history_spec",
    "default_action",
    "reset_rows_mask",
    "seeded_generator",
]


def reset_rows_mask(
    tensordict: TensorDictBase | None, n_envs: int, device: torch.device, everything: bool
) -> torch.Tensor:
    """Which environments a reset call resets, as a bool tensor of shape (n_envs,)."""
    mask = None if everything or tensordict is None else tensordict.get("_reset", None)
    if mask is None:
        return torch.ones(n_envs, dtype=torch.bool, device=device)
    return mask.reshape(n_envs, -1).any(-1)


def seeded_generator(
    generator: torch.Generator | None, seed: int | None, device: torch.device
) -> torch.Generator:
    """``generator`` if it already lives on ``device``; else a new one seeded with ``seed``
    (a draw from torch's global generator when ``seed`` is None, so torch.manual_seed rules)."""
    if generator is not None and generator.device == torch.device(device):
        return generator
    if seed is None:
        seed = int(torch.randint(0, 2**62, (), dtype=torch.long))
    generator = torch.Generator(device=device)
    generator.manual_seed(seed)
    return generator


def action_bounds(action_spec, action_shape: torch.Size, device):
    """(low, high) of one environment's action, or (None, None) for an unbounded spec."""
    if not isinstance(action_spec, Bounded):
        return None, None
    low = action_spec.space.low.reshape(-1, *action_shape)[0].to(device)
    high = action_spec.space.high.reshape(-1, *action_shape)[0].to(device)
    return low, high


def default_action(action_spec, action_shape: torch.Size, device, value, name: str) -> torch.Tensor:
    """``value`` broadcast to one action, or zeros clipped into the bounds when it is None."""
    if value is None:
        action = torch.zeros(action_shape, dtype=action_spec.dtype, device=device)
        low, high = action_bounds(action_spec, action_shape, device)
        if low is not None:
            action = torch.maximum(torch.minimum(action, high), low)
        return action
    action = torch.as_tensor(value, dtype=action_spec.dtype, device=device)
    try:
        return action.expand(action_shape).clone()
    except RuntimeError as error:
        raise ValueError(
            f"{name} of shape {tuple(action.shape)} does not broadcast to the action shape "
            f"{tuple(action_shape)}; pass a scalar or a tensor of that shape"
        ) from error


def action_history_spec(action_spec, batch: torch.Size, length: int):
    """The spec of ``length`` past actions per environment: (*batch, length, *action)."""
    action_shape = action_spec.shape[len(batch) :]
    shape = (*batch, length, *action_shape)
    if isinstance(action_spec, Bounded):

        def widen(bound):
            return bound.unsqueeze(-len(action_shape) - 1).expand(shape).clone()

        return Bounded(
            widen(action_spec.space.low),
            widen(action_spec.space.high),
            shape=shape,
            dtype=action_spec.dtype,
            device=action_spec.device,
        )
    return Unbounded(shape=shape, dtype=action_spec.dtype, device=action_spec.device)


class SeededTransform(Transform):
    """A transform with its own seeded generator, acting on its parent's action."""

    _seed: int | None = None
    _generator: torch.Generator | None = None

    def set_seed(self, seed: int) -> None:
        """Reseeds the transform's generator (takes effect immediately)."""
        self._seed = int(seed)
        if self._generator is not None:
            self._generator.manual_seed(self._seed)

    def _action_spec(self):
        return self.parent.full_action_spec[self.parent.action_key]
