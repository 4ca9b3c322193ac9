"""Each private TorchRL attribute torchrl_delay reads (``torchrl_delay._torchrl``), and each
private hook its losses override, against TorchRL's public behaviour: a TorchRL upgrade
that moves one fails here, by name."""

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


# --- the LossModule and SACLoss internals of the SAC-family losses -------------------------

def _sac_loss(loss_class=None, **kwargs):
    from torchrl.data import Bounded
    from torchrl.objectives import SACLoss

    from torchrl_delay.models import make_actor, make_qvalue

    spec = Bounded(-1.0, 1.0, shape=(2,))
    actor = make_actor("observation", 3, spec, [8])
    with torch.no_grad():
        actor(TensorDict({"observation": torch.zeros(4, 3)}, [4]))
    critic = make_qvalue(["observation"], 3 + 2, [8])
    return (loss_class or SACLoss)(actor, critic, num_qvalue_nets=2, action_spec=spec,
                                   **kwargs)


def _batch(n: int = 6) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({
        "observation": torch.randn(n, 3, generator=g), "action": torch.rand(n, 2, generator=g),
        ("next", "observation"): torch.randn(n, 3, generator=g),
        ("next", "reward"): torch.randn(n, 1, generator=g),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
        ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool)}, [n])


def test_sac_temperature_is_exp_log_alpha_clamped_and_detached():
    from torchrl_delay._torchrl import sac_temperature

    loss = _sac_loss(alpha_init=0.5, max_alpha=0.3)
    alpha = sac_temperature(loss)
    assert not alpha.requires_grad and loss.log_alpha.requires_grad
    assert alpha.item() == pytest.approx(0.3)  # clamped to max_alpha
    assert alpha.item() == pytest.approx(loss.log_alpha.detach().exp().item())


def test_detached_critic_params_are_the_critics_without_gradient():
    from torchrl_delay._torchrl import detached_critic_params

    loss = _sac_loss()
    detached = detached_critic_params(loss)
    online = loss.qvalue_network_params
    assert set(detached.keys(True, True)) == set(online.keys(True, True))
    for key in online.keys(True, True):
        assert torch.equal(detached[key], online[key]) and not detached[key].requires_grad


def test_priority_weights_are_read_from_the_batch_where_the_loss_uses_them():
    from torchrl_delay._torchrl import priority_weights

    batch = _batch()
    assert priority_weights(_sac_loss(), batch) is None
    batch["priority_weight"] = torch.linspace(0.1, 1.0, 6)
    assert torch.equal(priority_weights(_sac_loss(), batch), batch["priority_weight"])
    assert priority_weights(_sac_loss(use_prioritized_weights=False), batch) is None


def test_reduce_loss_follows_the_reduction_and_applies_the_weights():
    from torchrl_delay._torchrl import reduce_loss

    value, batch = torch.arange(6.0), _batch()
    assert reduce_loss(_sac_loss(), value, batch, None) == value.mean()
    assert reduce_loss(_sac_loss(reduction="sum"), value, batch, None) == value.sum()
    assert reduce_loss(_sac_loss(), value, batch, torch.ones(6)) == value.mean()
    weighted = reduce_loss(_sac_loss(), value, batch, torch.tensor([0, 0, 0, 1.0, 1, 1]))
    assert weighted != value.mean()


def test_sac_loss_still_calls_the_hooks_our_losses_override():
    from torchrl.objectives import SACLoss

    called = []

    class Probe(SACLoss):
        def _set_in_keys(self):
            called.append("_set_in_keys")
            super()._set_in_keys()

        def _forward_value_estimator_keys(self, **kwargs):
            called.append("_forward_value_estimator_keys")
            super()._forward_value_estimator_keys(**kwargs)

        def _alpha_loss(self, log_prob):
            called.append("_alpha_loss")
            return super()._alpha_loss(log_prob)

    from torchrl.objectives import SoftUpdate

    loss = _sac_loss(Probe)
    SoftUpdate(loss, tau=0.005)
    loss.make_value_estimator(gamma=0.9)
    loss.set_keys(reward="reward")  # a set_keys forwards the keys to the value estimator
    loss(_batch())
    assert {"_set_in_keys", "_forward_value_estimator_keys", "_alpha_loss"} <= set(called)
