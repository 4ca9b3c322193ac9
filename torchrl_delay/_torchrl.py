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
from torchrl.data.replay_buffers.samplers import RandomSampler, SliceSampler
from torchrl.envs import EnvBase

__all__ = ["UniformStartSliceSampler", "detached_critic_params", "draws_like_random_sampler",
           "priority_weights", "random_indices", "reduce_loss", "render", "sac_temperature",
           "storage_leaves"]


class UniformStartSliceSampler(SliceSampler):
    """TorchRL's ``SliceSampler`` with every stored transition equally likely as a start.

    ``SliceSampler`` draws a trajectory uniformly, then a start in it: a 5-step episode
    weighs as much as a 1000-step one, so on InvertedPendulum, whose early episodes fall in
    a few steps, most slices would come from failures. DC/AC's replay draws sub-trajectory
    starts uniformly. This draws the trajectory in proportion to its length, and
    ``SliceSampler`` then draws the start uniformly within it (with ``span=(False, True)``
    every stored step can start a slice), which together is a uniform start. TorchRL's
    own way, ``PrioritizedSliceSampler`` at ``alpha=0``, needs its C++ sum tree, which the
    CPU wheel of torchrl 0.15 lacks (``RuntimeError: SumSegmentTreeFp32 is not available``).

    Private hook: ``SliceSampler._sample_slices(..., traj_idx)``, which takes the drawn
    trajectories and samples the rest (``tests/test_torchrl_private.py``).
    """

    def _sample_slices(self, lengths, start_idx, stop_idx, seq_length, num_slices,
                       storage_length, traj_idx=None, *, storage):
        if traj_idx is None:
            traj_idx = torch.multinomial(lengths.to(torch.float), num_slices, replacement=True,
                                         generator=self._rng)
        return super()._sample_slices(lengths, start_idx, stop_idx, seq_length, num_slices,
                                      storage_length, traj_idx, storage=storage)


def draws_like_random_sampler(buffer: ReplayBuffer) -> bool:
    """Whether `random_indices` draws what ``buffer.sample()`` draws."""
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


# --- LossModule and SACLoss internals the SAC-family losses read (torchrl 0.15) -------------
# Besides these reads, the losses override three of TorchRL's subclass hooks, by their
# private names: ``_set_in_keys``, ``_forward_value_estimator_keys`` (LossModule) and
# ``_alpha_loss`` (SACLoss); the tests check that SACLoss still calls each. (The transforms
# extend ``torch.nn.Module._apply`` to move their queues with ``.to()``, torch's own hook.)
# Where a public API covers a read, it is used instead: ``LossModule.value_estimator``, and
# ``TensorDict.lerp_`` for the seed stack's soft update.

def sac_temperature(loss) -> torch.Tensor:
    """α = exp(log α), clamped to the loss's bounds, without gradient (``SACLoss._alpha``)."""
    return loss._alpha


def detached_critic_params(loss):
    """The critics' parameters without gradient, cached for one forward pass
    (``SACLoss._cached_detached_qvalue_params``): what the actor's loss reads."""
    return loss._cached_detached_qvalue_params


def priority_weights(loss, tensordict) -> torch.Tensor | None:
    """The replay's importance weights where the loss uses them, else None
    (``LossModule._maybe_get_priority_weight``)."""
    return loss._maybe_get_priority_weight(tensordict)


def reduce_loss(loss, value: torch.Tensor, tensordict, weights: torch.Tensor | None
                ) -> torch.Tensor:
    """``value`` reduced as the loss's ``reduction`` says, weighted by ``weights`` and masked
    as the batch says (``LossModule._reduce_loss``)."""
    return loss._reduce_loss(value, tensordict=tensordict, weights=weights)
