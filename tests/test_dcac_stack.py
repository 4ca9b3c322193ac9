"""DCACSeedStack: one stacked update of K seeds equals K separate DCACLoss updates."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_delay.models import make_actor, make_qvalue, make_value
from torchrl_delay.objectives import DCACLoss, SACFamilyLoss
from torchrl_delay.objectives.dcac import usable_steps
from torchrl_delay.objectives.dcac_stack import DCACSeedStack
from torchrl_delay.transforms import StateLayout

S, H, A, B, K, GAMMA = 3, 4, 2, 16, 3, 0.9
LAYOUT = StateLayout(S, H, A)
#: float32 rounding of the batched products' other summation order (measured: <= 5e-7)
TOLERANCE = 1e-5


def _loss(seed: int, target: str = "paper", temperature_loss: str = "alpha",
          fixed_alpha: bool = False) -> DCACLoss:
    torch.manual_seed(seed)
    spec = Bounded(-2.0, 2.0, (A,))
    actor = make_actor("delayed_state", LAYOUT.size, spec, hidden=[8, 8])
    value = make_value("delayed_state", LAYOUT.size, hidden=[8, 8])
    loss = DCACLoss(actor, value, LAYOUT, alpha_init=0.3 + 0.2 * seed, action_spec=spec,
                    gamma=GAMMA, target=target, temperature_loss=temperature_loss,
                    fixed_alpha=fixed_alpha)
    with torch.no_grad():  # targets apart from the online critics, as after soft updates
        for param in loss.target_value_network_params.values(True, True):
            param.add_(0.3 * torch.randn_like(param))
    return loss


def _batch(seed: int) -> TensorDict:
    """B slices of H steps whose n differ per sample and per seed: seed 0's ages are high
    (long chains), the others' lower; episode ends, terminals and cut slices among them."""
    g = torch.Generator().manual_seed(100 + seed)
    age = torch.randint(0 if seed else 2, H + 1, (B, H), generator=g)
    done = torch.rand(B, H, generator=g) < 0.15
    terminated = done & (torch.rand(B, H, generator=g) < 0.6)
    mask = torch.ones(B, H, dtype=torch.bool)
    mask[: B // 4, H - 1] = False  # slices cut where the stored episode ends
    return TensorDict({
        "delayed_state": torch.randn(B, H, LAYOUT.size, generator=g),
        ("collector", "mask"): mask,
        "next": {"delayed_state": torch.randn(B, H, LAYOUT.size, generator=g),
                 "state_age": age.unsqueeze(-1),
                 "arrived_reward": torch.randn(B, H, 1, generator=g),
                 "done": done.unsqueeze(-1), "terminated": terminated.unsqueeze(-1)},
    }, [B, H])


def _stacked(stack: DCACSeedStack, batches: list[TensorDict]) -> dict:
    return {key: torch.stack([b.get(key) for b in batches]) for key in stack.in_keys}


def _noise(stack: DCACSeedStack, seed: int) -> torch.Tensor:
    torch.manual_seed(200 + seed)
    return stack.draw_noise(B, A)


def _grads(loss: DCACLoss) -> list[torch.Tensor | None]:
    return [*(p.grad for p in loss.actor_network_params.values(True, True)),
            *(p.grad for p in loss.value_network_params.values(True, True)), loss.log_alpha.grad]


def _needed_per_seed(batches: list[TensorDict]) -> list[torch.Tensor]:
    return [usable_steps(b["next", "state_age"].squeeze(-1), b["collector", "mask"],
                         b["next", "done"].squeeze(-1), b["next", "terminated"].squeeze(-1))
            for b in batches]


@pytest.mark.parametrize("target", ["paper", "rlrd"])
@pytest.mark.parametrize(("temperature_loss", "fixed_alpha"),
                         [("alpha", False), ("log_alpha", False), ("alpha", True)],
                         ids=["alpha", "log_alpha", "fixed"])
@pytest.mark.parametrize("seeds", [1, K], ids=["one_seed", "k_seeds"])
def test_stacked_terms_and_gradients_equal_k_separate_losses(target, temperature_loss,
                                                             fixed_alpha, seeds):
    """Every term and gradient of seed k equals its own DCACLoss's on its batch, with the
    noise its loss draws from the same generator state (draw_noise's order is the loss's)."""
    losses = [_loss(k, target, temperature_loss, fixed_alpha) for k in range(seeds)]
    stack = DCACSeedStack(losses, lr=1e-3, tau=0.01, sequential=False)
    batches = [_batch(k) for k in range(seeds)]
    if seeds > 1:  # the seeds need different chain lengths: the padded rows are exercised
        ns = _needed_per_seed(batches)
        assert len({int((n > 1).sum()) for n in ns}) > 1 and max(int(n.max()) for n in ns) == H
    noise = torch.stack([_noise(stack, k) for k in range(seeds)], 1)
    mine = stack.terms(_stacked(stack, batches), noise[0], actor=True, critic=True)
    (mine["loss_value"] + mine["loss_actor"] + mine["loss_alpha"]).sum().backward()
    stacked_grads = [p.grad for p in stack._trained()]
    for k, loss in enumerate(losses):
        torch.manual_seed(200 + k)
        theirs = loss(batches[k].clone())
        for name in DCACSeedStack.metrics:
            assert float(mine[name][k].detach()) == pytest.approx(
                float(theirs[name].detach()), abs=TOLERANCE, rel=1e-5), (k, name)
        (theirs["loss_value"] + theirs["loss_actor"] + theirs["loss_alpha"]).backward()
        for stacked_grad, grad in zip(stacked_grads, _grads(loss), strict=True):
            if grad is None:  # α fixed: no seed's temperature gets a gradient
                assert fixed_alpha and stacked_grad is None
                continue
            torch.testing.assert_close(stacked_grad[k], grad, atol=TOLERANCE, rtol=1e-5)
    if seeds > 1:  # the check can fail: seed 1's gradients are not seed 0's
        assert not torch.allclose(stacked_grads[0][1], _grads(losses[0])[0], atol=1e-4)


def _separate_update(loss: DCACLoss, optimizer, batch: TensorDict, seed: int,
                     sequential: bool, tau: float) -> None:
    """One single-seed update as the train loop's Run.update takes it, then the soft update."""
    torch.manual_seed(200 + seed)
    steps = [loss.critic_terms, loss.actor_terms] if sequential else [loss.forward]
    for terms_of in steps:
        terms = terms_of(batch.clone())
        optimizer.zero_grad(set_to_none=True)
        sum(v for key, v in terms.items() if key.startswith("loss_")).backward()
        optimizer.step()
    with torch.no_grad():
        for target, source in zip(loss.target_value_network_params.values(True, True),
                                  loss.value_network_params.values(True, True), strict=True):
            target.lerp_(source, 1 - (1 - tau))


def _adam(loss: DCACLoss) -> torch.optim.Adam:
    return torch.optim.Adam([{"params": list(loss.actor_network_params.values(True, True))},
                             {"params": list(loss.value_network_params.values(True, True))},
                             {"params": [loss.log_alpha]}], lr=1e-2)


@pytest.mark.parametrize("sequential", [False, True], ids=["joint", "sequential"])
@pytest.mark.parametrize("fixed_alpha", [False, True], ids=["learned_alpha", "fixed_alpha"])
def test_stacked_updates_train_like_k_separate_optimisers(sequential, fixed_alpha):
    """Three updates, Adam and the soft update included, against per-seed Adams; stored back,
    each seed's parameters, targets, α and Adam state are its own run's."""
    losses = [_loss(k, fixed_alpha=fixed_alpha) for k in range(K)]
    copies = [_loss(k, fixed_alpha=fixed_alpha) for k in range(K)]
    optimizers = [_adam(c) for c in copies]
    stack = DCACSeedStack(losses, lr=1e-2, tau=0.1, sequential=sequential)
    for step in range(3):
        batches = [_batch(10 * step + k) for k in range(K)]
        noise = torch.stack([_noise(stack, 10 * step + k) for k in range(K)], 1)
        assert noise.shape == (2 if sequential else 1, K, H, B, A)
        terms = stack.update(_stacked(stack, batches), noise)
        assert set(terms) == set(DCACSeedStack.metrics)
        for k, (copy, optimizer) in enumerate(zip(copies, optimizers, strict=True)):
            _separate_update(copy, optimizer, batches[k], 10 * step + k, sequential, 0.1)
    fresh = [_loss(50 + k, fixed_alpha=fixed_alpha) for k in range(K)]
    fresh_optimizers = [_adam(c) for c in fresh]
    stack.store(fresh, fresh_optimizers)
    for mine, theirs, mine_opt, their_opt in zip(fresh, copies, fresh_optimizers, optimizers,
                                                 strict=True):
        for name in ("actor_network_params", "value_network_params",
                     "target_value_network_params"):
            for x, y in zip(getattr(mine, name).values(True, True),
                            getattr(theirs, name).values(True, True), strict=True):
                torch.testing.assert_close(x, y, atol=TOLERANCE, rtol=1e-5)
        torch.testing.assert_close(mine.log_alpha, theirs.log_alpha, atol=TOLERANCE, rtol=1e-5)
        their_state, mine_state = (o.state_dict()["state"] for o in (their_opt, mine_opt))
        assert mine_state.keys() == their_state.keys() and len(mine_state) > 0
        for index, state in their_state.items():
            assert float(mine_state[index]["step"]) == float(state["step"]) == 3
            torch.testing.assert_close(mine_state[index]["exp_avg"], state["exp_avg"],
                                       atol=TOLERANCE, rtol=1e-4)
    if fixed_alpha:  # α stays where it started, and Adam holds no state for it
        assert [float(c.log_alpha.exp()) for c in fresh] == pytest.approx(
            [0.3 + 0.2 * k for k in range(K)])
        assert len(fresh_optimizers[0].state_dict()["state"]) == len(
            list(fresh[0].actor_network_params.values(True, True))) + len(
            list(fresh[0].value_network_params.values(True, True)))


def _whole_chains(seed: int) -> TensorDict:
    """A batch whose every slice uses all H steps (n = H for every sample)."""
    batch = _batch(seed)
    batch["next", "state_age"].fill_(H)
    batch["next", "done"].zero_()
    batch["next", "terminated"].zero_()
    batch["collector", "mask"].fill_(True)
    return batch


@pytest.mark.parametrize("whole", [False, True], ids=["padded", "one_seed_whole"])
def test_the_chain_computes_each_seeds_needed_steps_and_zeros_the_rest(whole):
    """Step i of seed k's sample b holds a resampled action iff i < its needed steps; the
    seed that needs the most rows sets the width, and the others' other rows leave no trace
    (they stay zero), whether they were padding or a seed needed every row."""
    losses = [_loss(k) for k in range(K)]
    stack = DCACSeedStack(losses, lr=1e-3, tau=0.01, sequential=False)
    batches = [_whole_chains(0) if whole else _batch(0)] + [_batch(k) for k in range(1, K)]
    needed = torch.stack(_needed_per_seed(batches))
    assert bool((needed[0] == H).all()) == whole
    x = torch.stack([b["delayed_state"] for b in batches])
    noise = torch.stack([_noise(stack, k) for k in range(K)], 0)[:, 0]  # (K, T, B, A)
    new, log_prob = stack._resample(x, noise, needed)
    kept = torch.arange(H) < needed.unsqueeze(-1)  # (K, B, T)
    assert (log_prob[kept] != 0).all() and not log_prob[~kept].any()
    assert (new[kept].abs().sum(-1) > 0).all() and not new[~kept].any()


def test_losses_that_cannot_be_stacked_are_refused_with_the_reason():
    spec = Bounded(-torch.ones(A), torch.ones(A), shape=(A,))
    sac = SACFamilyLoss(make_actor("observation", S, spec, hidden=(8,)),
                        make_qvalue(["observation"], S + A, hidden=(8,)),
                        num_qvalue_nets=2, loss_function="l2", action_spec=spec)
    assert "not a DCACLoss" in DCACSeedStack.refusal(sac)
    with pytest.raises(ValueError, match=r"losses\[1\]: cannot be stacked: it is a SACFamily"):
        DCACSeedStack([_loss(0), sac], lr=1e-3, tau=0.01, sequential=False)
    with pytest.raises(ValueError, match=r"losses\[1\]: another class or choices"):
        DCACSeedStack([_loss(0), _loss(1, target="rlrd")], lr=1e-3, tau=0.01, sequential=False)
    with pytest.raises(ValueError, match=r"losses\[1\]: another class or choices"):
        DCACSeedStack([_loss(0), _loss(1, fixed_alpha=True)], lr=1e-3, tau=0.01,
                      sequential=False)
    stack = DCACSeedStack([_loss(0)], lr=1e-3, tau=0.01, sequential=False)
    short = _batch(0)[:, : H - 1]
    with pytest.raises(ValueError, match=f"batch: slices of H = {H} steps expected, got 3"):
        stack.terms(_stacked(stack, [short]), torch.zeros(1, H, B, A), True, True)


# --- in the train recipe -----------------------------------------------------------------------

@pytest.mark.parametrize("order", ["joint", "sequential"])
def test_a_run_trains_through_the_stack_as_through_its_loss(order, tmp_path, monkeypatch):
    """A single-seed DC/AC run updates through DCACLoss (``LossUpdate``: the stack is slower
    at one seed). Made to take the stack's update at K = 1, the same config trains the same
    transitions and updates, to parameters equal to float32 rounding (the same draws, in the
    same order, through another implementation)."""
    from tests.test_dcac import TINY, _cfg
    from torchrl_delay.training import train, updates
    from torchrl_delay.training.checkpoint import load

    cfg = _cfg("algo=dcac", "env=inverted_pendulum", "delay.low=1", "delay.high=3",
               f"update_order={order}", *TINY)

    def refused(*args, **kwargs):
        raise AssertionError("a single-seed DC/AC run took the stack's update")

    with monkeypatch.context() as patch:
        patch.setattr(updates, "StackUpdate", refused)
        separate = train({**cfg, "run_dir": str(tmp_path / "loss")})
    monkeypatch.setattr(DCACSeedStack, "single_seed", True)
    stacked = train({**cfg, "run_dir": str(tmp_path / "stacked")})
    for key in ("frames", "updates", "episodes", "replay"):
        assert stacked[key] == separate[key], key
    assert stacked["updates"] > 0
    mine, theirs = (load(tmp_path / name / "checkpoint.pt")["loss"]["loss"]
                    for name in ("stacked", "loss"))
    assert mine.keys() == theirs.keys()
    for key in mine:
        torch.testing.assert_close(mine[key], theirs[key], atol=TOLERANCE, rtol=1e-4)
