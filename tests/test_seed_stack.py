"""SeedStack: one stacked update of K seeds equals K separate BPQLLoss / SACLoss updates."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_delay.models import make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss, SACFamilyLoss
from torchrl_delay.objectives.seed_stack import SeedStack, seed_stack_refusal

B, S, A, DELTA, K = 7, 3, 2, 2, 3
X = S + DELTA * A
#: float32 rounding of the batched products' other summation order (measured: <= 3e-7)
TOLERANCE = 1e-5


def _loss(kind: str, seed: int, temperature_loss: str = "log_alpha", **kwargs):
    torch.manual_seed(seed)
    spec = Bounded(-torch.ones(A), torch.ones(A), shape=(A,))
    if kind == "bpql":
        actor = make_actor("augmented_state", X, spec, hidden=(8, 8))
        critic = make_qvalue(["true_observation"], S + A, hidden=(8, 8))
        loss = BPQLLoss(actor, critic, alpha_init=0.5 + seed, action_spec=spec,
                        temperature_loss=temperature_loss, **kwargs)
    else:
        actor = make_actor("observation", S, spec, hidden=(8, 8))
        critic = make_qvalue(["observation"], S + A, hidden=(8, 8))
        loss = SACFamilyLoss(actor, critic, num_qvalue_nets=2, loss_function="l2",
                             alpha_init=0.5 + seed, action_spec=spec,
                             temperature_loss=temperature_loss, **kwargs)
    loss.make_value_estimator(gamma=0.9)
    with torch.no_grad():  # targets apart from the critics, as after some soft updates
        for value in loss.target_qvalue_network_params.values(True, True):
            value.add_(0.1 * torch.randn_like(value))
    return loss


def _batch(seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(100 + seed)
    terminated = torch.rand(B, 1, generator=g) < 0.3
    keys = {"augmented_state": X, "true_observation": S, "observation": S}
    return TensorDict({
        **{k: torch.randn(B, n, generator=g) for k, n in keys.items()},
        "action": torch.rand(B, A, generator=g) * 2 - 1,
        "next": {**{k: torch.randn(B, n, generator=g) for k, n in keys.items()},
                 "reward": torch.randn(B, 1, generator=g), "terminated": terminated,
                 "truncated": torch.zeros_like(terminated), "done": terminated},
    }, [B])


def _noise(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(200 + seed)
    return torch.randn(2, B, A, generator=g)


def _stacked_batch(stack: SeedStack, batches: list[TensorDict]) -> dict:
    keys = {stack.actor.in_key, stack.critic_key, "action", ("next", stack.actor.in_key),
            ("next", stack.critic_key), ("next", "reward"), ("next", "terminated")}
    return {key: torch.stack([b.get(key) for b in batches]) for key in keys}


def _separate_terms(loss, batch: TensorDict, noise: torch.Tensor) -> dict[str, torch.Tensor]:
    """The loss's own terms, its two draws replaced by ``noise`` (a', then ã)."""
    draws = iter(noise)
    real = torch.Tensor.normal_

    def scripted(tensor, *args, **kwargs):
        return tensor.copy_(next(draws))

    torch.Tensor.normal_ = scripted
    try:
        return dict(loss(batch.clone()).items())
    finally:
        torch.Tensor.normal_ = real


def _flat_grads(loss) -> list[torch.Tensor]:
    return [*(p.grad for p in loss.actor_network_params.values(True, True)),
            *(p.grad for p in loss.qvalue_network_params.values(True, True)), loss.log_alpha.grad]


@pytest.mark.parametrize("kind", ["bpql", "sac"])
@pytest.mark.parametrize("temperature_loss", ["log_alpha", "alpha"])
@pytest.mark.parametrize("seeds", [1, K], ids=["one_seed", "k_seeds"])
def test_stacked_terms_and_gradients_equal_k_separate_losses(kind, temperature_loss, seeds):
    """The train loop's update, for one seed or K, against TorchRL's SACLoss (BPQLLoss is
    SACLoss's own forward with BPQL's keys) on the same batch and noise."""
    losses = [_loss(kind, seed, temperature_loss) for seed in range(seeds)]
    stack = SeedStack(losses, lr=1e-3, tau=0.01, sequential=False)
    batches, noises = [_batch(k) for k in range(seeds)], [_noise(k) for k in range(seeds)]
    batch = _stacked_batch(stack, batches)
    noise = torch.stack(noises, 1)
    critic = stack.critic_terms(batch, noise[0])
    actor = stack.actor_terms(batch, noise[1])
    (critic + actor["loss_actor"] + actor["loss_alpha"]).sum().backward()
    stacked_grads = [p.grad for p in stack._trained()]
    for k, loss in enumerate(losses):
        terms = _separate_terms(loss, batches[k], noises[k])
        mine = {"loss_qvalue": critic, **actor}
        for name in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy"):
            assert float(mine[name][k].detach()) == pytest.approx(float(terms[name]),
                                                                  abs=TOLERANCE), name
        sum(v for key, v in terms.items() if key.startswith("loss_")).backward()
        for mine, theirs in zip(stacked_grads, _flat_grads(loss), strict=True):
            assert theirs is not None and mine[k].shape == theirs.shape
            torch.testing.assert_close(mine[k], theirs, atol=TOLERANCE, rtol=1e-5)
    if seeds > 1:  # the check can fail: another seed's gradients are not this seed's
        assert not torch.allclose(stacked_grads[0][1], _flat_grads(losses[0])[0], atol=1e-4)


@pytest.mark.parametrize("fixed_alpha", [False, True], ids=["tuned_alpha", "fixed_alpha"])
@pytest.mark.parametrize("sequential", [False, True])
@pytest.mark.parametrize("seeds", [1, K], ids=["one_seed", "k_seeds"])
def test_stacked_updates_train_like_k_separate_optimisers(sequential, seeds, fixed_alpha):
    """Three updates, Adam and the soft update included, against per-seed Adams; with
    ``fixed_alpha`` too (its runs take the stack as every SAC-family run does), α stays."""
    losses = [_loss("bpql", seed, fixed_alpha=fixed_alpha) for seed in range(seeds)]
    copies = [_loss("bpql", seed, fixed_alpha=fixed_alpha) for seed in range(seeds)]
    optimizers = [torch.optim.Adam([
        {"params": list(c.actor_network_params.values(True, True))},
        {"params": list(c.qvalue_network_params.values(True, True))},
        {"params": [c.log_alpha]}], lr=1e-2) for c in copies]
    stack = SeedStack(losses, lr=1e-2, tau=0.1, sequential=sequential)
    for step in range(3):
        batches = [_batch(10 * step + k) for k in range(seeds)]
        noises = [_noise(10 * step + k) for k in range(seeds)]
        stack.update(_stacked_batch(stack, batches), torch.stack(noises, 1))
        for copy, optimizer, batch, noise in zip(copies, optimizers, batches, noises,
                                                 strict=True):
            if sequential:
                _sequential_step(copy, optimizer, batch, noise)
            else:
                terms = _separate_terms(copy, batch, noise)
                optimizer.zero_grad()
                sum(v for key, v in terms.items() if key.startswith("loss_")).backward()
                optimizer.step()
            with torch.no_grad():
                for target, source in zip(copy.target_qvalue_network_params.values(True, True),
                                          copy.qvalue_network_params.values(True, True),
                                          strict=True):
                    target.lerp_(source, 1 - (1 - 0.1))
    fresh = [_loss("bpql", 50 + seed, fixed_alpha=fixed_alpha) for seed in range(seeds)]
    fresh_optimizers = [torch.optim.Adam([
        {"params": list(c.actor_network_params.values(True, True))},
        {"params": list(c.qvalue_network_params.values(True, True))},
        {"params": [c.log_alpha]}], lr=1e-2) for c in fresh]
    stack.store(fresh, fresh_optimizers)
    for mine, theirs, mine_opt, their_opt in zip(fresh, copies, fresh_optimizers, optimizers,
                                                 strict=True):
        for a, b in ((mine.actor_network_params, theirs.actor_network_params),
                     (mine.qvalue_network_params, theirs.qvalue_network_params),
                     (mine.target_qvalue_network_params, theirs.target_qvalue_network_params)):
            for x, y in zip(a.values(True, True), b.values(True, True), strict=True):
                torch.testing.assert_close(x, y, atol=TOLERANCE, rtol=1e-5)
        torch.testing.assert_close(mine.log_alpha, theirs.log_alpha, atol=TOLERANCE, rtol=1e-5)
        if fixed_alpha:  # α₀ = 0.5 + seed, as each copy was made
            assert float(theirs.log_alpha.exp()) == pytest.approx(
                0.5 + fresh.index(mine), rel=1e-6)
        their_state = their_opt.state_dict()["state"]
        mine_state = mine_opt.state_dict()["state"]
        assert mine_state.keys() == their_state.keys() and len(mine_state) > 0
        for index, state in their_state.items():
            assert float(mine_state[index]["step"]) == float(state["step"]) == 3
            torch.testing.assert_close(mine_state[index]["exp_avg"], state["exp_avg"],
                                       atol=TOLERANCE, rtol=1e-4)


def _sequential_step(loss, optimizer, batch, noise) -> None:
    """BPQL's code's order on one loss: the critic's step, then the actor's and α's."""
    draws = iter(noise)
    real = torch.Tensor.normal_
    torch.Tensor.normal_ = lambda tensor, *a, **k: tensor.copy_(next(draws))
    try:
        critic = loss.critic_terms(batch.clone())
        optimizer.zero_grad()
        critic["loss_qvalue"].backward()
        optimizer.step()
        actor = loss.actor_terms(batch.clone())
        optimizer.zero_grad(set_to_none=True)
        (actor["loss_actor"] + actor["loss_alpha"]).backward()
        optimizer.step()
    finally:
        torch.Tensor.normal_ = real


def test_load_then_store_is_a_round_trip():
    losses = [_loss("sac", seed) for seed in range(K)]
    stack = SeedStack(losses, lr=1e-3, tau=0.01, sequential=True)
    fresh = [_loss("sac", 9 + seed) for seed in range(K)]
    optimizers = [torch.optim.Adam(c.parameters()) for c in fresh]
    stack.store(fresh, optimizers)
    for mine, theirs in zip(fresh, losses, strict=True):
        for x, y in zip(mine.parameters(), theirs.parameters(), strict=True):
            assert torch.equal(x, y)


def test_losses_that_cannot_be_stacked_are_refused_with_the_reason():
    smooth = _loss("sac", 0)
    smooth.loss_function = "smooth_l1"
    assert "loss_function" in seed_stack_refusal(smooth)
    with pytest.raises(ValueError, match=r"losses\[1\]: cannot be stacked: loss_function"):
        SeedStack([_loss("sac", 0), smooth], lr=1e-3, tau=0.01, sequential=False)
    with pytest.raises(ValueError, match=r"losses\[1\]: another class"):
        SeedStack([_loss("sac", 0), _loss("bpql", 1)], lr=1e-3, tau=0.01, sequential=False)
    with pytest.raises(ValueError, match="losses: at least one"):
        SeedStack([], lr=1e-3, tau=0.01, sequential=False)
