"""VDPO and conservative-VDPO: the belief's reconstruction and KL terms by hand, its
causality, the delayed policy's inputs, the loop's steps, the reference
policy's update, training runs, and Proposition 3.1."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
import torch
from conftest import examples
from hydra import compose, initialize_config_dir
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch.distributions import Normal, kl_divergence
from torchrl.data import Bounded
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_delay import check_policy_keys
from torchrl_delay.belief import BeliefTransformer, DelayedBeliefPolicy
from torchrl_delay.models import make_actor, make_qvalue
from torchrl_delay.objectives import SACFamilyLoss
from torchrl_delay.objectives.vdpo import VDPOBeliefLoss
from torchrl_delay.training import ConfigError, train, validate
from torchrl_delay.training.builders import make_env, make_learner
from torchrl_delay.training.checkpoint import load

ROOT = Path(__file__).resolve().parents[1]
TINY = ["total_frames=300", "frames_per_batch=50", "init_random_frames=100", "update_after=100",
        "batch_size=8", "hidden=[8]", "algo.belief_width=8", "algo.belief_layers=1",
        "algo.kl_every=50",
        "eval_every=150", "eval_episodes=1", "checkpoint_every=150", "env.max_episode_steps=40",
        "logger=csv", "progress=false", "threads=1"]
S, A, D = 3, 2, 4


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)


def _pieces():
    torch.manual_seed(0)
    spec = Bounded(-1.0, 1.0, (A,))
    reference = make_actor("true_observation", S, spec, hidden=[8])
    belief = BeliefTransformer(S, A, D, width=8, heads=2, layers=2, dropout=0.0)
    return reference, belief, spec


def _batch(batch: int = 5) -> TensorDict:
    torch.manual_seed(1)
    return TensorDict({"observation": torch.randn(batch, S),
                       "action_history": torch.rand(batch, D, A) * 2 - 1,
                       "true_state_window": torch.randn(batch, D * S)}, [batch])


def test_reconstruction_and_kl_are_the_hand_computed_values():
    reference, belief, _ = _pieces()
    loss = VDPOBeliefLoss(belief, reference)
    batch = _batch()
    out = loss(batch)
    states, loc, scale = belief(batch["observation"], batch["action_history"])
    true = batch["true_state_window"].view(5, D, S)
    expected_rec = sum(((states[b, i] - true[b, i]) ** 2).mean() for b in range(5)
                       for i in range(D)) / (5 * D)
    torch.testing.assert_close(out["loss_reconstruction"], expected_rec)
    kls = []
    for b in range(5):
        for i in range(D):  # token i against the reference at s_{t-Δ+i+1}, torch's own KL
            ref_loc, ref_scale = reference.module[0].module(true[b, i])
            kls.append(kl_divergence(Normal(loc[b, i], scale[b, i]),
                                     Normal(ref_loc, ref_scale)).mean())
    torch.testing.assert_close(out["loss_kl"], torch.stack(kls).mean())


def test_the_kl_term_trains_the_belief_and_never_the_reference():
    reference, belief, _ = _pieces()
    loss = VDPOBeliefLoss(belief, reference)
    out = loss(_batch())
    assert not set(map(id, reference.parameters())) & set(map(id, loss.parameters()))
    grads = torch.autograd.grad(out["loss_kl"], list(reference.parameters()) +
                                list(belief.parameters()), allow_unused=True)
    reference_grads = grads[: len(list(reference.parameters()))]
    assert all(g is None for g in reference_grads)
    assert any(g is not None and g.abs().sum() > 0 for g in grads[len(reference_grads):])
    # the decoder is trained by the reconstruction alone, the policy head by the KL alone
    decoder = torch.autograd.grad(out["loss_kl"], list(belief.decoder.parameters()),
                                  allow_unused=True, retain_graph=True)
    assert all(g is None for g in decoder)


def _encoder_parameters(belief: BeliefTransformer) -> list[torch.nn.Parameter]:
    head = set(map(id, belief.head_parameters()))
    return [p for p in belief.parameters() if id(p) not in head]


def test_the_kl_step_leaves_the_encoder_without_gradient():
    """The authors' VDPO.py computes the embedding without gradient in its KL step: the KL
    reaches the policy head and nothing else."""
    reference, belief, _ = _pieces()
    loss = VDPOBeliefLoss(belief, reference, kl_every=10)
    loss.kl_terms(_batch())["loss_kl"].backward()
    encoder = _encoder_parameters(belief)
    assert len(encoder) > 10 and all(p.grad is None for p in encoder)
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in belief.head_parameters())


def test_a_kl_burst_does_not_move_the_reconstruction():
    reference, belief, _ = _pieces()
    loss = VDPOBeliefLoss(belief, reference, kl_every=10)
    optimizer = torch.optim.Adam(belief.parameters(), lr=1e-2)
    batch = _batch(32)

    def step(term: str) -> None:
        optimizer.zero_grad(set_to_none=True)  # as the train loop's step
        loss(batch)[term].backward() if term != "loss_kl" else \
            loss.kl_terms(batch)[term].backward()
        optimizer.step()

    for _ in range(20):  # Adam has moments for the encoder before the burst
        step("loss_reconstruction")
    before = loss(batch)["loss_reconstruction"].detach()
    for _ in range(20):
        step("loss_kl")
    torch.testing.assert_close(loss(batch)["loss_reconstruction"].detach(), before,
                               rtol=0, atol=0)


def test_the_block_and_the_initialisation_are_vdpos():
    torch.manual_seed(0)
    belief = BeliefTransformer(S, A, D, width=16, heads=2, layers=1, dropout=0.0)
    linears = [m for m in belief.modules() if isinstance(m, torch.nn.Linear)]
    weights = torch.cat([m.weight.flatten() for m in linears])
    assert weights.std().item() == pytest.approx(0.02, rel=0.1)
    assert all(m.bias is None or not m.bias.any() for m in linears)
    block = belief.blocks[0]
    x = torch.randn(3, D, 16)
    normed = block.norm1(x)  # x = norm(x); x = x + attn(x); x = x + mlp(norm(x))
    attended = block.attention(normed, normed, normed, attn_mask=block.causal)[0]
    expected = normed + attended
    expected = expected + block.mlp(block.norm2(expected))
    torch.testing.assert_close(block(x), expected)


@settings(max_examples=examples(15), deadline=None)
@given(seed=st.integers(0, 2**16), length=st.integers(2, 6), heads=st.sampled_from([1, 2]),
       layers=st.integers(1, 2), batch=st.integers(1, 3), data=st.data())
def test_a_later_action_never_changes_an_earlier_token(seed, length, heads, layers, batch,
                                                       data):
    """The belief is causal: token i reads a_{t-Δ}..a_{t-Δ+i} only. Changing the actions from
    position j on leaves tokens 0..j-1, and their states, locs and scales, bitwise unchanged
    (in eval mode: no dropout; with and without autograd, which take different attention
    paths), and changes token j."""
    position = data.draw(st.integers(1, length - 1), label="position")
    torch.manual_seed(seed)
    belief = BeliefTransformer(S, A, length, width=8, heads=heads, layers=layers,
                               dropout=0.1).eval()
    state = torch.randn(batch, S)
    actions = torch.rand(batch, length, A) * 2 - 1
    changed = actions.clone()
    changed[:, position:] = torch.rand(batch, length - position, A) * 2 - 1
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            before = (belief.tokens(state, actions), *belief(state, actions))
            after = (belief.tokens(state, changed), *belief(state, changed))
        for ours, theirs in zip(before, after, strict=True):
            assert torch.equal(ours[:, :position], theirs[:, :position])
        assert not torch.equal(before[0][:, position], after[0][:, position])


def test_the_width_must_divide_by_the_heads():
    with pytest.raises(ValueError, match="width: got 10; allowed: a multiple of heads"):
        BeliefTransformer(S, A, D, width=10, heads=3)


def test_the_delayed_policy_reads_only_what_the_agent_observes():
    _, belief, spec = _pieces()
    policy = DelayedBeliefPolicy(belief, spec.space.low, spec.space.high)
    assert policy.in_keys == ["observation", "action_history"]
    check_policy_keys(policy)
    batch = _batch()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        first = policy(batch.clone())["action"]
        changed = batch.clone()
        changed["true_state_window"] = changed["true_state_window"] + 100.0
        torch.testing.assert_close(policy(changed)["action"], first)
    assert (first.abs() <= 1).all()
    # the token the agent acts with is the last one: s_t after all Δ actions
    _, loc, _ = belief(batch["observation"], batch["action_history"])
    torch.testing.assert_close(first, torch.tanh(loc[:, -1]))


def test_the_reference_policy_update_is_sacs_on_the_true_state(tmp_path):
    cfg = _cfg("algo=vdpo", f"run_dir={tmp_path}", *TINY)
    env = make_env(validate(cfg), 0)
    learner = make_learner(validate(cfg), env)
    reference = learner.loss
    assert isinstance(reference, SACFamilyLoss)
    assert reference.actor_network.in_keys == ["true_observation"]
    # the same SAC loss built by hand on "observation" from the same parameters
    spec = env.full_action_spec["action"]
    actor = make_actor("observation", 4, spec, hidden=[8])
    critic = make_qvalue(["observation"], 4 + 1, hidden=[8])
    plain = SACFamilyLoss(actor, critic, num_qvalue_nets=2, loss_function="l2",
                          alpha_init=cfg["alpha_init"], action_spec=spec,
                          temperature_loss=cfg["temperature_loss"])
    plain.make_value_estimator(gamma=cfg["gamma"])
    plain.load_state_dict(reference.state_dict())
    torch.manual_seed(2)
    td = env.rollout(20)
    renamed = td.clone()
    for prefix in ((), ("next",)):
        renamed.set((*prefix, "observation"), td.get((*prefix, "true_observation")))
    torch.manual_seed(3)
    ours = reference(td.clone())
    torch.manual_seed(3)
    theirs = plain(renamed)
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        torch.testing.assert_close(ours[key], theirs[key])


@pytest.mark.parametrize("algo", ["vdpo", "conservative_vdpo"])
def test_vdpo_trains_and_its_saved_policy_evaluates(algo, tmp_path):
    cfg = _cfg(f"algo={algo}", f"run_dir={tmp_path}", *TINY)
    summary = train(cfg)
    assert summary["finished"] and summary["frames"] == 300
    env = make_env(validate(cfg), 0)
    learner = make_learner(validate(cfg), env)
    check_policy_keys(learner.policy, env)
    from torchrl_delay.training.evaluation import evaluate_saved_policy

    assert len(evaluate_saved_policy(tmp_path, episodes=1)) == 1


def test_conservative_vdpo_under_random_delays_trains_exactly_as_vdpo_under_constant_delay(
    tmp_path,
):
    """Proposition 3.1 for VDPO: the conservative agent's inputs, and the true states the
    belief learns from, do not depend on the delays, so at one seed the two runs are one
    computation. The random-delay run simulates and checks every arrival."""
    runs = {}
    for name, overrides in {"constant": ["algo=vdpo"],
                            "random": ["algo=conservative_vdpo", "check_arrivals=true"],
                            "control": ["algo=conservative_vdpo", "delay.high=4"]}.items():
        folder = tmp_path / name
        summary = train(_cfg(f"run_dir={folder}", *overrides, *TINY))
        runs[name] = ([e["returns"] for e in summary["evaluations"]],
                      load(folder / "checkpoint.pt")["loss"])

    def same(a, b):
        if runs[a][0] != runs[b][0]:
            return False
        return all(torch.equal(x, y) for part in ("loss", "model")
                   for x, y in zip(runs[a][1][part].values(), runs[b][1][part].values(),
                                   strict=True))

    assert same("constant", "random")
    assert not same("constant", "control")  # Δmax 4 against 5: another computation


def test_kl_steps_come_in_bursts_on_vdpos_schedule(tmp_path, monkeypatch):
    """k KL-only steps after every k-th update, and no KL term in the updates themselves."""
    from torchrl_delay.training.loop import Run, start_collector

    cfg = _cfg("algo=vdpo", f"run_dir={tmp_path}", *TINY, "algo.kl_every=4")
    run = Run(validate(cfg))
    batches = iter(start_collector(run))
    while len(run.buffer) < 20:
        run.writer.extend(next(batches))
    belief_loss = run.learner.model_loss
    assert "loss_kl" not in run.learner.losses(run.buffer.sample())
    calls = []
    original = belief_loss.kl_terms
    monkeypatch.setattr(belief_loss, "kl_terms", lambda batch: calls.append(run.updates)
                        or original(batch))
    run.update(3)
    assert calls == []  # updates 1..3
    run.update(6)  # updates 4..9: bursts after the 4th and the 8th
    assert len(calls) == 8
    with pytest.raises(ValueError, match="kl_every: got 0"):
        type(belief_loss)(belief_loss.belief, run.learner.actor, kl_every=0)


def test_the_loops_steps_move_only_the_parameters_their_terms_reach(tmp_path, monkeypatch):
    """Run.update's optimiser steps leave every parameter their terms give no gradient
    bitwise where it was, whatever Adam's moments hold for it: each KL step of a burst moves
    the policy head and nothing else (not the belief's encoder and decoder, the reference
    actor, the critics or α), and a later update leaves the head where the burst put it.
    (Zero gradients instead of None, ``zero_grad(set_to_none=False)``, let Adam's momentum
    move them: the encoder drift of a KL burst.)"""
    from torchrl_delay.training.loop import Run, start_collector

    run = Run(validate(_cfg("algo=vdpo", f"run_dir={tmp_path}", *TINY, "algo.kl_every=2")))
    batches = iter(start_collector(run))
    while len(run.buffer) < 20:
        run.writer.extend(next(batches))
    params = [p for group in run.optimizer.param_groups for p in group["params"]]
    head = set(map(id, run.learner.model_loss.belief.head_parameters()))
    is_head = [id(p) in head for p in params]
    assert 0 < sum(is_head) < len(params)

    def snapshot() -> list[torch.Tensor]:
        return [p.detach().clone() for p in params]

    def moved(before: list[torch.Tensor], after: list[torch.Tensor]) -> list[bool]:
        return [not torch.equal(a, b) for a, b in zip(before, after, strict=True)]

    belief_loss = run.learner.model_loss
    snapshots = []
    original = belief_loss.kl_terms
    monkeypatch.setattr(belief_loss, "kl_terms", lambda batch: snapshots.append(snapshot())
                        or original(batch))
    run.update(2)  # two updates (Adam has moments for all but the head), then 2 KL steps
    snapshots.append(snapshot())
    assert len(snapshots) == 3
    for before, after in itertools.pairwise(snapshots):  # each KL step of the burst
        assert moved(before, after) == is_head
    run.update(1)  # an update after the burst: everything but the head
    assert moved(snapshots[-1], snapshot()) == [not h for h in is_head]


@pytest.mark.parametrize(("overrides", "key"), [
    (["algo=vdpo", "algo.kl_every=0"], "algo.kl_every"),
    (["algo=vdpo", "algo.belief_width=10", "algo.belief_heads=3"], "algo.belief_width"),
    (["algo=vdpo", "algo.view=latest"], "algo.view"),
    (["algo=vdpo", "algo.belief_dropout=1.5"], "algo.belief_dropout"),
    (["algo=vdpo", "algo.belief_layers=0"], "algo.belief_layers"),
])
def test_bad_vdpo_settings_fail_at_start_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ": "):
        validate(_cfg(*overrides))


def test_outside_an_exploration_context_the_policies_act_as_torchrls_actor():
    """TorchRL's ProbabilisticActor returns its mode when no exploration type is set; the
    fast actor and the belief policy do the same (one action, twice), and sample under
    RANDOM."""
    from torchrl_delay.models import FastTanhActor

    reference, belief, spec = _pieces()
    batch = TensorDict({"true_observation": torch.randn(6, S)}, [6])
    fast = FastTanhActor(reference)
    torch.testing.assert_close(fast(batch.clone())["action"], fast(batch.clone())["action"])
    torch.testing.assert_close(fast(batch.clone())["action"], reference(batch.clone())["action"])
    with set_exploration_type(ExplorationType.RANDOM):
        assert not torch.equal(fast(batch.clone())["action"], fast(batch.clone())["action"])
    policy = DelayedBeliefPolicy(belief, spec.space.low, spec.space.high)
    observed = _batch(6)
    torch.testing.assert_close(policy(observed.clone())["action"],
                               policy(observed.clone())["action"])
    with set_exploration_type(ExplorationType.RANDOM):
        assert not torch.equal(policy(observed.clone())["action"],
                               policy(observed.clone())["action"])
