"""BPQLLoss against a hand-computed reference on a fixed batch, its gradients and its keys."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch.distributions.utils import _standard_normal
from torch.nn import functional as F
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate

from torchrl_delay.models import make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss

B, S, A, DELTA = 6, 3, 2, 2
X = S + DELTA * A


def _spec():
    return Bounded(-torch.ones(A), torch.ones(A), shape=(A,))


def _loss(x_key="augmented_state", s_key="true_observation", **kwargs):
    torch.manual_seed(0)
    actor = make_actor(x_key, X, _spec(), hidden=(8,))
    critic = make_qvalue([s_key], S + A, hidden=(8,))
    loss = BPQLLoss(actor, critic, **kwargs)
    loss.make_value_estimator(gamma=0.9)
    return loss


def _batch(x_key="augmented_state", s_key="true_observation") -> TensorDict:
    g = torch.Generator().manual_seed(1)
    terminated = torch.tensor([False, True, False, False, True, False]).unsqueeze(-1)
    truncated = torch.tensor([False, False, True, False, False, False]).unsqueeze(-1)
    return TensorDict(
        {
            x_key: torch.randn(B, X, generator=g),
            s_key: torch.randn(B, S, generator=g),
            "action": torch.rand(B, A, generator=g) * 2 - 1,
            "next": {
                x_key: torch.randn(B, X, generator=g),
                s_key: torch.randn(B, S, generator=g),
                "reward": torch.randn(B, 1, generator=g),
                "terminated": terminated,
                "truncated": truncated,
                "done": terminated | truncated,
            },
        },
        [B],
    )


def _mlp_forward(params: list[torch.Tensor], inputs: torch.Tensor) -> torch.Tensor:
    """Linear-ReLU-Linear from a flat [w0, b0, w1, b1] list."""
    return F.linear(F.relu(F.linear(inputs, params[0], params[1])), params[2], params[3])


def _tanh_normal(actor_params, x, eps):
    out = _mlp_forward(actor_params, x)
    loc, log_std = out.chunk(2, -1)
    std = log_std.clamp(-20, 2).exp()
    u = loc + std * eps
    log_prob = (-0.5 * eps**2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
    return torch.tanh(u), log_prob


def _reference(loss: BPQLLoss, td: TensorDict, seed: int) -> dict[str, torch.Tensor]:
    """The paper's equations (Appendix B), written out with plain tensors."""
    actor = [p.detach() for p in loss.actor_network_params.values(True, True)]
    critics = [
        [p[i].detach() for p in loss.qvalue_network_params.values(True, True)] for i in range(2)
    ]
    targets = [
        [p[i].detach() for p in loss.target_qvalue_network_params.values(True, True)]
        for i in range(2)
    ]
    alpha = loss.log_alpha.detach().exp()
    gamma = 0.9
    torch.manual_seed(seed)
    eps_next = _standard_normal((B, A), dtype=torch.float32, device="cpu")
    eps_now = _standard_normal((B, A), dtype=torch.float32, device="cpu")
    x, s, a = td["augmented_state"], td["true_observation"], td["action"]
    x2, s2 = td["next", "augmented_state"], td["next", "true_observation"]
    r = td["next", "reward"].squeeze(-1)
    term = td["next", "terminated"].squeeze(-1).float()
    a2, logp2 = _tanh_normal(actor, x2, eps_next)
    q_next = torch.stack([_mlp_forward(t, torch.cat([s2, a2], -1)) for t in targets]).squeeze(-1)
    y = r + gamma * (1 - term) * (q_next.min(0).values - alpha * logp2)
    q_now = torch.stack([_mlp_forward(c, torch.cat([s, a], -1)) for c in critics]).squeeze(-1)
    loss_q = ((q_now - y) ** 2).mean(-1).sum()
    a_new, logp = _tanh_normal(actor, x, eps_now)
    q_new = torch.stack([_mlp_forward(c, torch.cat([s, a_new], -1)) for c in critics])
    loss_pi = (alpha * logp - q_new.squeeze(-1).min(0).values).mean()
    loss_alpha = (-loss.log_alpha.detach() * (logp + (-A))).mean()
    return {"loss_qvalue": loss_q, "loss_actor": loss_pi, "loss_alpha": loss_alpha,
            "entropy": -logp.mean(), "alpha": alpha}


def test_loss_values_match_the_hand_computed_reference():
    loss, td = _loss(), _batch()
    torch.manual_seed(7)
    out = loss(td.clone())
    expected = _reference(loss, td, seed=7)
    assert set(out.keys()) >= {"loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"}
    for name, value in expected.items():
        torch.testing.assert_close(out[name], value, rtol=1e-5, atol=1e-6, msg=name)
    assert out["alpha"].item() == pytest.approx(0.2)  # Table 4


def test_truncation_does_not_cut_the_bootstrap():
    """Row 2 is truncated, not terminated: its target must still bootstrap."""
    loss, td = _loss(), _batch()
    torch.manual_seed(7)
    base = loss(td.clone())["loss_qvalue"]
    cut = td.clone()
    cut["next", "terminated"][2] = True
    torch.manual_seed(7)
    assert not torch.allclose(loss(cut)["loss_qvalue"], base)
    no_trunc = td.clone()
    no_trunc["next", "truncated"][:] = False
    no_trunc["next", "done"] = no_trunc["next", "terminated"].clone()
    torch.manual_seed(7)
    torch.testing.assert_close(loss(no_trunc)["loss_qvalue"], base)


def _grad_owners(loss: BPQLLoss, term: str) -> dict[str, bool]:
    loss.zero_grad(set_to_none=True)
    torch.manual_seed(3)
    loss(_batch())[term].backward()
    def moved(params):
        return any(p.grad is not None and p.grad.abs().sum() > 0 for p in params)
    return {
        "actor": moved(loss.actor_network_params.values(True, True)),
        "critic": moved(loss.qvalue_network_params.values(True, True)),
        "alpha": loss.log_alpha.grad is not None and loss.log_alpha.grad.abs() > 0,
        "target": moved(loss.target_qvalue_network_params.values(True, True)),
    }


def test_each_loss_moves_only_its_own_parameters():
    loss = _loss()
    assert _grad_owners(loss, "loss_qvalue") == {
        "actor": False, "critic": True, "alpha": False, "target": False}
    assert _grad_owners(loss, "loss_actor") == {
        "actor": True, "critic": False, "alpha": False, "target": False}
    assert _grad_owners(loss, "loss_alpha") == {
        "actor": False, "critic": False, "alpha": True, "target": False}


def test_soft_update_moves_targets_by_polyak_0_995():
    loss = _loss()
    updater = SoftUpdate(loss, eps=0.995)
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.add_(1.0)
    before = [t.clone() for t in loss.target_qvalue_network_params.values(True, True)]
    live = [p.clone() for p in loss.qvalue_network_params.values(True, True)]
    updater.step()
    after = list(loss.target_qvalue_network_params.values(True, True))
    for b, p, a in zip(before, live, after, strict=True):
        torch.testing.assert_close(a, 0.995 * b + 0.005 * p)


def test_targets_start_equal_to_the_critics_and_twins_differ():
    loss = _loss()
    for p, t in zip(loss.qvalue_network_params.values(True, True),
                    loss.target_qvalue_network_params.values(True, True), strict=True):
        torch.testing.assert_close(p.data, t.data)
    first = next(iter(loss.qvalue_network_params.values(True, True)))
    assert not torch.equal(first[0], first[1])


def test_set_keys_remaps_both_views_and_the_data_keys():
    with pytest.raises(ValueError, match="augmented_state"):  # the defaults do not fit
        _loss(x_key="x", s_key="s")
    loss = _loss(x_key="x", s_key="s", augmented_state_key="x", state_key="s")
    with pytest.raises(ValueError, match="qvalue_network"):
        loss.set_keys(state="other")
    assert loss.tensor_keys.state == "s"  # undone
    loss.set_keys(state="s", reward="r")
    td = _batch(x_key="x", s_key="s")
    td["next", "r"] = td["next"].pop("reward")
    out = loss(td)
    assert torch.isfinite(out["loss_qvalue"])
    assert ("next", "r") in loss.in_keys
    assert {("next", "s"), ("next", "x"), "s", "x"} <= set(loss.in_keys)


@pytest.mark.parametrize(
    ("actor_key", "critic_keys", "message"),
    [
        ("true_observation", ["true_observation"], "actor_network"),
        ("augmented_state", ["augmented_state"], "conservative-SAC"),
        ("augmented_state", ["observation"], "qvalue_network"),
    ],
)
def test_modules_reading_the_wrong_view_are_refused(actor_key, critic_keys, message):
    in_features = X if actor_key == "augmented_state" else S
    critic_features = (X if critic_keys == ["augmented_state"] else S) + A
    actor = make_actor(actor_key, in_features, _spec(), (8,))
    critic = make_qvalue(critic_keys, critic_features, (8,))
    with pytest.raises(ValueError, match=message):
        BPQLLoss(actor, critic)


def test_value_network_is_refused():
    with pytest.raises(ValueError, match="value_network"):
        BPQLLoss(
            make_actor("augmented_state", X, _spec(), (8,)),
            make_qvalue(["true_observation"], S + A, (8,)),
            value_network=torch.nn.Linear(1, 1),
        )


@pytest.mark.parametrize("mode", ["random", "deterministic"])
def test_fast_actor_acts_exactly_as_the_probabilistic_actor(mode):
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_delay.models import FastTanhActor

    spec = Bounded(torch.full((A,), -2.0), torch.full((A,), 3.0), shape=(A,))
    actor = make_actor("augmented_state", X, spec, (16,))
    fast = FastTanhActor(actor)
    td = TensorDict({"augmented_state": torch.randn(B, X)}, [B])
    with set_exploration_type(ExplorationType(mode)), torch.no_grad():
        torch.manual_seed(5)
        expected = actor(td.clone())["action"]
        torch.manual_seed(5)
        got = fast(td.clone())["action"]
    torch.testing.assert_close(got, expected)
    assert set(dict(fast.named_parameters())) == {
        f"actor.{name}" for name, _ in actor.named_parameters()}
