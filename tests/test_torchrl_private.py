"""Each private TorchRL attribute torchrl_delay reads (``torchrl_delay._torchrl``) against
TorchRL's public behaviour: a TorchRL upgrade that moves one fails here, by name."""

from __future__ import annotations

import gymnasium
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv

from torchrl_delay._torchrl import (
    UniformStartSliceSampler,
    draws_like_random_sampler,
    random_indices,
    render,
    storage_leaves,
)


def _buffer(size: int = 40) -> TensorDictReplayBuffer:
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
    buffer.extend(TensorDict({"x": torch.arange(size, dtype=torch.float32).unsqueeze(-1),
                              ("next", "y"): -torch.arange(size)}, batch_size=[size]))
    return buffer


def test_random_indices_are_the_draw_buffer_sample_makes():
    buffer = _buffer()
    assert draws_like_random_sampler(buffer)
    torch.manual_seed(3)
    sampled = [buffer.sample()["index"] for _ in range(3)]
    torch.manual_seed(3)
    drawn = [random_indices(buffer, 8) for _ in range(3)]  # and the stream goes on alike
    assert all(torch.equal(a, b) for a, b in zip(drawn, sampled, strict=True))
    assert not torch.equal(drawn[0], drawn[1])


def test_storage_leaves_are_the_stored_rows():
    buffer = _buffer()
    x, y = storage_leaves(buffer, ["x", ("next", "y")])
    index = torch.tensor([0, 7, 39])
    stored = buffer.storage[index]
    assert torch.equal(x[index], stored["x"]) and torch.equal(y[index], stored["next", "y"])


def test_render_reaches_the_gymnasium_env_under_the_torchrl_wrappers():
    env = TransformedEnv(GymEnv("InvertedPendulum-v5"), DoubleToFloat())
    assert isinstance(env.base_env._env, gymnasium.Env)
    env.reset()
    with pytest.raises(AttributeError, match="Unexpected mode: None"):  # MuJoCo's own answer
        render(env)  # to an env made without a render_mode: the call reached it


def test_the_slice_sampler_hook_takes_the_drawn_trajectories():
    """``SliceSampler._sample_slices(..., traj_idx)`` samples slices of the trajectories it is
    given: with every draw on the 2-step episode, every slice starts there."""
    done = torch.zeros(20, 1, dtype=torch.bool)
    done[[1, 19]] = True
    sampler = UniformStartSliceSampler(slice_len=3, end_key=("next", "done"),
                                       strict_length=False, span=(False, True),
                                       output_layout="batch_time")
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100), sampler=sampler,
                                    batch_size=3 * 500)
    buffer.extend(TensorDict({"step": torch.arange(20), ("next", "done"): done}, [20]))
    original = sampler._sample_slices
    sampler._sample_slices = lambda lengths, *args, traj_idx=None, **kwargs: original(
        lengths, *args, traj_idx=torch.zeros(500, dtype=torch.long), **kwargs)
    batch = buffer.sample()
    assert batch.shape == (500, 3) and set(batch["step"][:, 0].tolist()) <= {0, 1}
    assert not batch["collector", "mask"].all()  # the 2-step episode cuts 3-step slices
