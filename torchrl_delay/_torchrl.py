"""The private TorchRL attributes torchrl_delay relies on, in one place.

Each is read here and nowhere else; ``tests/test_torchrl_private.py`` checks every one against
TorchRL's public behaviour, so an upgrade that moves one fails there, by name, instead of
somewhere inside a training run.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs import EnvBase

__all__ = ["draws_like_random_sampler", "random_indices", "render", "storage_leaves"]


def draws_like_random_sampler(buffer: ReplayBuffer) -> bool:
    """Whether :func:`random_indices` draws what ``buffer.sample()`` draws."""
    return type(buffer.sampler) is RandomSampler and buffer.storage.ndim == 1


def random_indices(buffer: ReplayBuffer, batch_size: int) -> torch.Tensor:
    """The indices ``buffer.sample()`` would draw next, from the same generator call:
    ``RandomSampler.sample`` -> ``Storage._rand_given_ndim`` for a 1-dim storage, without
    the ~0.1 ms a call that its ``compile_disable`` wrapper costs."""
    storage = buffer.storage
    return torch.randint(0, len(storage), (batch_size,), generator=storage._rng,
                         device=getattr(storage, "device", None))


def storage_leaves(buffer: ReplayBuffer, keys: Sequence[NestedKey]) -> list[torch.Tensor]:
    """The storage's own tensors of ``keys`` (row i is the i-th stored transition), to index
    without building a tensordict. Valid until the storage is re-allocated."""
    stored = buffer.storage._storage
    return [stored.get(key) for key in keys]


def render(env: EnvBase):
    """A frame of the gymnasium environment under a (transformed) TorchRL ``GymEnv``."""
    return env.base_env._env.render()
