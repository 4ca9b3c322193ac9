"""DC/AC: the arrived rewards, x_t's layout, the loss against the paper's equations written out
sample by sample, the authors' recursion, the sub-trajectory replay, and a training run."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv
from torchrl.modules import TanhNormal

from tests.test_causal_replay import _Stream
from torchrl_delay import check_policy_keys
from torchrl_delay.delays import UniformDelay
from torchrl_delay.models import make_actor, make_value
from torchrl_delay.objectives import DCACLoss
from torchrl_delay.objectives.dcac import dcac_targets, usable_steps
from torchrl_delay.replay import CausalWriter
from torchrl_delay.training import ConfigError, train, validate
from torchrl_delay.training.builders import make_env, make_learner, make_replay_buffer
from torchrl_delay.transforms import ArrivedReward, DelayedObservation, StateLayout

ROOT = Path(__file__).resolve().parents[1]
TINY = ["total_frames=300", "frames_per_batch=50", "init_random_frames=100", "update_after=100",
        "batch_size=8", "hidden=[8]", "eval_every=150", "eval_episodes=1", "checkpoint_every=150",
        "env.max_episode_steps=40", "logger=csv", "progress=false", "threads=1"]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)


# --- the rewards that arrive -------------------------------------------------------------------

def _pendulum(low: int = 1, high: int = 3) -> TransformedEnv:
    env = TransformedEnv(GymEnv("InvertedPendulum-v5"), DoubleToFloat())
    env.append_transform(DelayedObservation(UniformDelay(low, high), "latest",
                                            info=["return", "used_step"], seed=3))
    env.append_transform(ArrivedReward())
    env.set_seed(0)
    return env


def test_arrived_rewards_are_the_increments_of_the_delivered_return():
    torch.manual_seed(0)
    td = _pendulum().rollout(200, break_when_any_done=False)
    reward = td["next", "reward"].squeeze(-1)
    used = td["next", "delay_used_step"].squeeze(-1)
    arrived = td["next", "arrived_reward"].squeeze(-1)
    done = td["next", "terminated"].squeeze(-1)
    start = 0
    for end in [int(i) for i in done.nonzero()]:  # each episode, by hand
        rewards = reward[start:end + 1]
        for t in range(start, end + 1):
            before = 0 if t == start else int(used[t - 1])
            if t == end:  # the terminal step delivers everything that was still in flight
                expected = rewards[max(before, 0):].sum()
            else:
                expected = rewards[max(before, 0):max(int(used[t]), 0)].sum()
            assert arrived[t] == pytest.approx(float(expected)), (start, t)
        assert arrived[start:end + 1].sum() == pytest.approx(float(rewards.sum()))
        start = end + 1
    assert start > 0, "no episode ended: the test checked nothing"


def test_the_true_return_restarts_with_each_episode_and_is_not_a_policy_input():
    torch.manual_seed(1)
    env = _pendulum()
    td = env.rollout(120, break_when_any_done=False)
    first = int(td["next", "done"].squeeze(-1).nonzero()[0])
    assert td["true_return"][first + 1].item() == 0.0
    assert td["next", "true_return"][first].item() == pytest.approx(
        float(td["next", "reward"][: first + 1].sum()))
    with pytest.raises(ValueError, match="true_return"):
        check_policy_keys(["observation", "true_return"])


# --- x_t's layout -------------------------------------------------------------------------------

def test_the_last_actions_are_replaced_per_row_as_a_loop_would():
    layout = StateLayout(state_size=2, history_length=4, action_size=2)
    x = torch.randn(5, layout.size)
    new = torch.randn(5, 4, 2)
    count = torch.tensor([0, 1, 2, 3, 4])
    out = layout.with_last_actions(x, new, count)
    for row in range(5):
        expected = x[row].clone()
        history = expected[2:10].view(4, 2)
        for j in range(int(count[row])):
            history[4 - int(count[row]) + j] = new[row, j]
        torch.testing.assert_close(out[row], expected)
        torch.testing.assert_close(layout.with_last_actions(x[row], new[row], int(count[row])),
                                   expected)


# --- the loss against the paper's equations ----------------------------------------------------

H, S, A, GAMMA = 3, 2, 1, 0.9


def _loss(target: str = "paper", temperature_loss: str = "alpha") -> DCACLoss:
    torch.manual_seed(0)
    layout = StateLayout(S, H, A)
    spec = Bounded(-2.0, 2.0, (A,))
    actor = make_actor("delayed_state", layout.size, spec, hidden=[8])
    value = make_value("delayed_state", layout.size, hidden=[8])
    loss = DCACLoss(actor, value, layout, alpha_init=0.5, action_spec=spec, gamma=GAMMA,
                    target=target, temperature_loss=temperature_loss)
    with torch.no_grad():  # target critics unlike the online ones: mixing them up must show
        for param in loss.target_value_network_params.values(True, True):
            param.add_(torch.randn_like(param))
    return loss


B = 8


def _batch() -> TensorDict:
    """Eight sub-trajectories of H = 3 steps, each bootstrapping elsewhere."""
    layout = StateLayout(S, H, A)
    torch.manual_seed(1)
    x = torch.randn(B, H, layout.size)
    x_next = torch.randn(B, H, layout.size)
    age = torch.tensor([[3, 3, 3],   # every step usable: n = 3
                        [1, 1, 3],   # x_2 saw a state the resampled a_0 changed: n = 1
                        [2, 2, 3],   # terminal out of x_1, which ã_0, ã_1 could have avoided:
                                     # n = 1, bootstrap at x̃_1 (not the behaviour's fall)
                        [3, 3, 3],   # truncated out of x_0: n = 1, bootstrap at x_1
                        [3, 3, 3],   # only 2 steps stored so far: n = 2
                        [0, 3, 3],   # a 0-step delay: n = 1, counted as off-policy
                        [3, 3, 3],   # terminal out of x_0: n = 1, no bootstrap
                        [3, 3, 3]])  # terminal out of x_2: n = 2, bootstrap at x̃_2
    done = torch.zeros(B, H, dtype=torch.bool)
    terminated = torch.zeros(B, H, dtype=torch.bool)
    done[2, 1] = terminated[2, 1] = True
    done[3, 0] = True
    done[6, 0] = terminated[6, 0] = True
    done[7, 2] = terminated[7, 2] = True
    mask = torch.ones(B, H, dtype=torch.bool)
    mask[4, 2] = False
    reward = torch.randn(B, H)
    return TensorDict({
        "delayed_state": x, ("collector", "mask"): mask,
        "next": {"delayed_state": x_next, "state_age": age.unsqueeze(-1),
                 "arrived_reward": reward.unsqueeze(-1), "done": done.unsqueeze(-1),
                 "terminated": terminated.unsqueeze(-1)},
    }, [B, H])


def _reference(loss: DCACLoss, batch: TensorDict, seed: int):
    """The paper's target and actor objective, sample by sample, with TorchRL's TanhNormal
    for the log-densities and the same noise draws as the loss (one (B, A) draw a step).
    A terminal transition ends the used steps before it unless it is the first one: its fall
    came from actions the resampling replaces."""
    alpha = loss.log_alpha.exp().item()
    net = loss.actor_network.module[0].module
    torch.manual_seed(seed)
    noise = [torch.randn(B, A) for _ in range(H)]
    x = batch["delayed_state"]
    new_actions = torch.zeros(B, H, A)
    log_probs = torch.zeros(B, H)
    with loss.actor_network_params.to_module(loss.actor_network):
        for i in range(H):
            for b in range(B):
                x_i = x[b, i].clone()
                hist = x_i[S:S + H * A].view(H, A)
                for j in range(i):  # ã_0..ã_{i-1} into the buffer's newest entries
                    hist[H - i + j] = new_actions[b, j]
                loc, scale = net(x_i)
                dist = TanhNormal(loc, scale, low=-2.0, high=2.0)
                action = torch.tanh(loc + scale * noise[i][b]) * 2.0
                new_actions[b, i] = action
                log_probs[b, i] = dist.log_prob(action).sum()
    ages = batch["next", "state_age"].squeeze(-1)
    mask, done = batch["collector", "mask"], batch["next", "done"].squeeze(-1)
    terminated = batch["next", "terminated"].squeeze(-1)
    reward = batch["next", "arrived_reward"].squeeze(-1)

    def values(params, state):
        outs = []
        for k in range(2):
            with params[k].to_module(loss.value_network):
                outs.append(loss.value_network(TensorDict({"delayed_state": state}, []))[
                    "state_value"])
        return torch.stack(outs).min(0).values.squeeze(-1)

    targets, objectives, ns = [], [], []
    for b in range(B):
        n = 0
        for j in range(1, H + 1):
            if not mask[b, j - 1] or ages[b, j - 1] < j:
                break
            if terminated[b, j - 1] and j > 1:
                break
            n = j
            if done[b, j - 1]:
                break
        n = max(n, 1)
        x_n = batch["next", "delayed_state"][b, n - 1].clone()
        hist = x_n[S:S + H * A].view(H, A)
        for j in range(n):
            hist[H - n + j] = new_actions[b, j]
        with torch.no_grad():
            bootstrap = 0.0 if terminated[b, n - 1] else float(
                values(loss.target_value_network_params, x_n))
            online = 0.0 if terminated[b, n - 1] else float(values(loss.value_network_params, x_n))
        targets.append(sum(GAMMA ** i * (reward[b, i] - alpha * log_probs[b, i])
                           for i in range(n)) + GAMMA ** n * bootstrap)
        objectives.append(sum(GAMMA ** i * (-alpha * log_probs[b, i]) for i in range(n))
                          + GAMMA ** n * online)
        ns.append(n)
    return torch.stack([torch.as_tensor(t) for t in targets]).float(), \
        torch.tensor([float(o) for o in objectives]), ns


def test_value_target_and_actor_loss_are_the_papers_equations():
    loss, batch = _loss(), _batch()
    y, objective, ns = _reference(loss, batch, seed=7)
    assert ns == [3, 1, 1, 1, 2, 1, 1, 2]
    torch.manual_seed(7)
    out = loss(batch.clone())
    v0 = loss._values(loss.value_network_params, batch["delayed_state"][:, 0]).squeeze(-1)
    expected_value_loss = (v0 - y).pow(2).mean(-1).sum(0)
    torch.testing.assert_close(out["loss_value"], expected_value_loss, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["loss_actor"], -objective.mean(), rtol=1e-5, atol=1e-5)
    assert out["steps_used"].item() == pytest.approx(sum(ns) / B)
    assert out["first_step_off_policy"].item() == pytest.approx(1 / B)


def test_a_fall_the_resampled_actions_could_avoid_is_not_in_the_target():
    """Sample 2 falls out of x_1 under the behaviour's a_0, a_1: its target bootstraps at x̃_1
    with the target critics, r̃_0 alone, and never the flushed r̃_1 or the terminal."""
    loss, batch = _loss(), _batch()
    flushed = batch.clone()
    flushed["next", "arrived_reward"][2, 1] = 1e6  # the flush with the fall: must not matter
    torch.manual_seed(7)
    out = loss.critic_terms(flushed)
    torch.manual_seed(7)
    torch.testing.assert_close(out["loss_value"], loss.critic_terms(batch)["loss_value"])
    torch.testing.assert_close(out["steps_used"], torch.tensor(12 / B))


@pytest.mark.parametrize("target", ["paper", "rlrd"])
def test_the_loss_module_computes_its_target_with_the_target_critics(target):
    """Through DCACLoss itself: the value loss equals (V(x_0) - y)² with y from dcac_targets
    on the target critics; swapping in the online critics changes it."""
    loss, batch = _loss(target), _batch()
    torch.manual_seed(3)
    out = loss.critic_terms(batch)
    torch.manual_seed(3)
    new, log_prob = loss._resample(batch)
    age = batch["next", "state_age"].squeeze(-1)
    done, terminated = (batch["next", key].squeeze(-1) for key in ("done", "terminated"))
    mask = batch["collector", "mask"]
    n = usable_steps(age, mask, done, terminated)
    rows = torch.arange(B)
    x_n = loss._bootstrap_state(batch, new, n)
    length = mask.long().cumprod(-1).sum(-1)
    reward = batch["next", "arrived_reward"].squeeze(-1)

    def value_loss(params):
        bootstrap = loss._values(params, x_n).min(0).values.squeeze(-1)
        y = dcac_targets(reward, log_prob.detach(), bootstrap, terminated[rows, n - 1], n,
                         GAMMA, loss._alpha, target, terminated[rows, length - 1])
        v = loss._values(loss.value_network_params, batch["delayed_state"][:, 0]).squeeze(-1)
        return (v - y.detach()).pow(2).mean(-1).sum(0)

    torch.testing.assert_close(out["loss_value"], value_loss(
        loss.target_value_network_params), rtol=1e-5, atol=1e-5)
    assert not torch.allclose(out["loss_value"], value_loss(loss.value_network_params))


def test_gradients_reach_only_what_they_should():
    loss, batch = _loss(), _batch()
    out = loss(batch)
    actor = list(loss.actor_network_params.values(True, True))
    value = list(loss.value_network_params.values(True, True))
    target = list(loss.target_value_network_params.values(True, True))

    def reaches(term, params):
        grads = torch.autograd.grad(out[term], params, allow_unused=True, retain_graph=True)
        return any(g is not None and g.abs().sum() > 0 for g in grads)

    assert reaches("loss_value", value) and not reaches("loss_value", actor)
    assert not reaches("loss_value", [loss.log_alpha])
    assert reaches("loss_actor", actor) and not reaches("loss_actor", value)
    assert not reaches("loss_actor", [loss.log_alpha])
    assert reaches("loss_alpha", [loss.log_alpha]) and not reaches("loss_alpha", actor)
    assert all(not p.requires_grad for p in target)


@pytest.mark.parametrize("form", ["alpha", "log_alpha"])
def test_the_temperature_loss_moves_alpha_toward_the_target_entropy(form):
    """loss_alpha = -mean(α (log π(ã_0 | x_0) + H̄)), log α in α's place for ``"log_alpha"``,
    written out on the batch; so a gradient step on it raises α when the entropy estimate
    -log π(ã_0 | x_0) is below the target H̄, and lowers it when it is above."""
    for target_entropy, raises in ((50.0, True), (-50.0, False)):
        loss, batch = _loss(temperature_loss=form), _batch()
        loss.target_entropy.fill_(target_entropy)
        torch.manual_seed(7)
        out = loss.actor_terms(batch)
        torch.manual_seed(7)
        log_prob = loss._resample(batch)[1][:, 0].detach()
        entropy = -log_prob.mean()
        assert (entropy < target_entropy) == raises
        scale = loss.log_alpha if form == "log_alpha" else loss.log_alpha.exp()
        expected = -sum(scale * (log_prob[b] + target_entropy) for b in range(B)) / B
        torch.testing.assert_close(out["loss_alpha"], expected)
        alpha = loss.log_alpha.exp().item()
        optimizer = torch.optim.SGD([loss.log_alpha], lr=1e-3)
        out["loss_alpha"].backward()
        optimizer.step()
        assert (loss.log_alpha.exp().item() > alpha) == raises
        assert loss.log_alpha.exp().item() != alpha


def test_the_actor_gradient_flows_through_the_resampled_buffer():
    """ã_0 enters x̃_1 and x̃_n: with the entropy terms off (α → 0), the actor still gets a
    gradient, through V(x̃_n) alone."""
    loss, batch = _loss(), _batch()
    with torch.no_grad():
        loss.log_alpha.fill_(-30.0)
    out = loss(batch)
    grads = torch.autograd.grad(out["loss_actor"],
                                list(loss.actor_network_params.values(True, True)))
    assert sum(g.abs().sum() for g in grads) > 0


@pytest.mark.parametrize("target", ["paper", "rlrd"])
def test_the_chain_stops_where_no_term_reads_it(target):
    """The loss resamples step i of a sample only while a term reads it (i < n; i <= n for
    the authors' recursion): its terms and gradients are those of the full chain up to the
    matrix products' summation order (fewer rows), and it draws the same noise."""
    loss, batch = _loss(target), _batch()
    params = [loss.log_alpha, *loss.actor_network_params.values(True, True),
              *loss.value_network_params.values(True, True)]

    def terms(full: bool):
        if full:  # the whole chain, every step of every sample
            loss.__dict__["_resample"] = lambda td, needed=None: DCACLoss._resample(loss, td)
        torch.manual_seed(7)
        out = loss(batch.clone())
        loss.__dict__.pop("_resample", None)
        grads = torch.autograd.grad(out["loss_value"] + out["loss_actor"] + out["loss_alpha"],
                                    params)
        return out, grads, torch.randn(4)  # what the generator draws next

    (partial, partial_grads, after), (full, full_grads, full_after) = terms(False), terms(True)
    for key in ("loss_value", "loss_actor", "loss_alpha", "entropy", "steps_used"):
        torch.testing.assert_close(partial[key], full[key], rtol=1e-6, atol=1e-7)
    for mine, theirs in zip(partial_grads, full_grads, strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-6, atol=1e-7)
    assert torch.equal(after, full_after)
    # and the steps left out are those no term reads: zeros where the full chain acts
    ns = torch.tensor([3, 1, 1, 1, 2, 1, 1, 2])
    needed = ns if target == "paper" else (ns + 1).clamp(max=H)
    torch.manual_seed(7)
    new, log_prob = loss._resample(batch, needed)
    torch.manual_seed(7)
    new_full, log_prob_full = loss._resample(batch)
    steps = torch.arange(H)
    kept = steps < needed.unsqueeze(-1)
    torch.testing.assert_close(log_prob[kept], log_prob_full[kept], rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(new[kept], new_full[kept], rtol=1e-6, atol=1e-7)
    assert not new[~kept].any()
    assert not log_prob[~kept].any() and log_prob_full[~kept].all()


def test_usable_steps_by_hand():
    age = torch.tensor([[1, 2, 3], [1, 1, 1], [3, 3, 3], [2, 2, 2], [3, 3, 3], [3, 3, 3]])
    real = torch.tensor([[1, 1, 1], [1, 1, 1], [1, 0, 0], [1, 1, 1], [1, 1, 1], [1, 1, 1]],
                        dtype=torch.bool)
    done = torch.tensor([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0]],
                        dtype=torch.bool)
    terminated = torch.zeros_like(done)
    terminated[4, 1] = terminated[5, 0] = True
    # a truncation out of x_1 is used (row 3); a termination out of x_1 is not (row 4);
    # one out of x_0 is (row 5)
    assert usable_steps(age, real, done, terminated).tolist() == [3, 1, 1, 2, 1, 1]


def _rlrd_recursion(c, bootstrap, n, slice_terminal, gamma):
    """The authors' backward recursion as rlrd/dcac.py writes it, in our words: the running
    sum is overwritten at every step after a sample's bootstrap step and not reset there."""
    nu = n - 1
    value = torch.zeros(c.shape[0])
    started = torch.zeros(c.shape[0])
    for i in reversed(range(int(nu.max()) + 1)):
        start = (nu == i).float()
        started = started + start
        value = c[:, i] + started * gamma * (value + start * bootstrap * (~slice_terminal))
    return value


def test_the_rlrd_target_is_the_authors_recursion_and_differs_from_the_paper_by_one_term():
    torch.manual_seed(0)
    reward, log_prob = torch.randn(5, 4), torch.randn(5, 4)
    bootstrap = torch.randn(5)
    n = torch.tensor([4, 1, 2, 4, 3])
    terminal = torch.tensor([False, False, True, False, False])  # out of x_{n-1}
    slice_terminal = torch.tensor([False, True, True, False, False])  # out of the last step
    alpha = torch.tensor(0.3)
    c = reward - alpha * log_prob
    rlrd = dcac_targets(reward, log_prob, bootstrap, terminal, n, 0.9, alpha, "rlrd",
                        slice_terminal)
    torch.testing.assert_close(rlrd, _rlrd_recursion(c, bootstrap, n, slice_terminal, 0.9))
    paper = dcac_targets(reward, log_prob, bootstrap, terminal, n, 0.9, alpha, "paper")
    # where n < max n the recursion adds γ^n c_n; where the slice ends in a terminal it drops
    # the bootstrap even if n stops before it (sample 1)
    extra = torch.where(n < n.max(), 0.9 ** n * c[torch.arange(5), n.clamp(max=3)], 0.0)
    dropped = torch.where(slice_terminal & ~terminal, 0.9 ** n * bootstrap, 0.0)
    torch.testing.assert_close(rlrd, paper + extra - dropped)


def test_the_rlrd_extra_term_spares_the_largest_n_even_below_the_slice_length():
    """The authors' recursion starts at the batch's largest n, which need not be T: the
    samples with that n get no γ^n c_n term, wherever it stands (here n = 3 < T = 4 for the
    first seed); the largest n is each seed's own (the second reaches T)."""
    torch.manual_seed(1)
    reward, log_prob = torch.randn(2, 5, 4), torch.randn(2, 5, 4)
    bootstrap = torch.randn(2, 5)
    n = torch.tensor([[3, 1, 2, 3, 2], [4, 1, 2, 4, 3]])
    terminal = torch.zeros(2, 5, dtype=torch.bool)
    slice_terminal = torch.tensor([[False, True, False, False, False]] * 2)
    alpha = torch.tensor(0.3)
    rlrd = dcac_targets(reward, log_prob, bootstrap, terminal, n, 0.9, alpha, "rlrd",
                        slice_terminal)
    for k in range(2):
        c = reward[k] - alpha * log_prob[k]
        torch.testing.assert_close(rlrd[k], _rlrd_recursion(c, bootstrap[k], n[k],
                                                            slice_terminal[k], 0.9))
    paper = dcac_targets(reward, log_prob, bootstrap, terminal, n, 0.9, alpha, "paper")
    largest = n == n.amax(-1, keepdim=True)
    kept = largest & ~slice_terminal
    assert kept[0].any() and int(n[0].max()) < reward.shape[-1]
    torch.testing.assert_close(rlrd[kept], paper[kept])  # nothing added where n is largest


# --- the sub-trajectory replay -----------------------------------------------------------------

@pytest.mark.parametrize("delay", [2, 4])
def test_slices_stay_in_one_episode_and_hold_only_observed_steps(delay):
    stream = _Stream([[7, 3, 12, 1, 9, 20, 5]], warmup=delay)
    train = validate(_cfg("algo=dcac", "delay=constant", f"delay.value={delay}",
                          "buffer_size=1000", "batch_size=64"))
    buffer = make_replay_buffer(train, make_env(train, 0))
    writer = CausalWriter(buffer, delay)
    checked = 0
    for _ in range(57 // 3):
        writer.extend(stream.batch(3))
        if len(buffer) < 1:
            continue
        seen = stream.observable(delay)
        batch = buffer.sample()
        assert batch.shape == (64, delay)
        frames, mask = batch["frame"], batch["collector", "mask"]
        assert mask[:, 0].all()
        for row in range(64):
            real = frames[row][mask[row]].tolist()
            assert real == list(range(real[0], real[0] + len(real)))  # consecutive
            assert all((0, f) in seen for f in real)  # observable when sampled
            episode = {stream.frames[0][f][0] for f in real}
            assert len(episode) == 1  # never across an episode end
            checked += 1
    assert checked > 500


def test_slice_starts_are_uniform_over_stored_steps():
    """TorchRL's SliceSampler draws episodes uniformly; ours draws starts uniformly."""
    stream = _Stream([[4, 40]], warmup=0)
    train = validate(_cfg("algo=dcac", "delay=constant", "delay.value=2", "buffer_size=4000",
                          "batch_size=4000"))
    buffer = make_replay_buffer(train, make_env(train, 0))
    CausalWriter(buffer, 0).extend(stream.batch(44))
    starts = buffer.sample()["frame"][:, 0]
    short_episode = (starts < 4).float().mean().item()
    assert short_episode == pytest.approx(4 / 44, abs=0.03)  # not 1/2


# --- the recipe ---------------------------------------------------------------------------------

def test_dcac_trains_and_fills_its_run_folder(tmp_path):
    cfg = _cfg("algo=dcac", "env=pendulum", "delay.low=1", "delay.high=3",
               f"run_dir={tmp_path}", *TINY)
    summary = train(cfg)
    assert summary["finished"] and summary["frames"] == 300
    files = {p.name for p in tmp_path.iterdir()}
    assert {"config.json", "evaluations.json", "checkpoint.pt", "policy.pt",
            "summary.json"} <= files
    env = make_env(validate(cfg), 0)
    learner = make_learner(validate(cfg), env)
    check_policy_keys(learner.policy, env)
    from torchrl_delay.training.evaluation import evaluate_saved_policy

    assert len(evaluate_saved_policy(tmp_path, episodes=1)) == 1


@pytest.mark.parametrize(("overrides", "key"), [
    (["algo=dcac"], "delay"),  # the default delays include 0
    (["algo=dcac", "delay.low=1", "algo.view=normal"], "algo.view"),
    (["algo=dcac", "delay.low=1", "algo.critic_key=augmented_state"], "algo.critic_key"),
    (["algo=dcac", "delay.low=1", "algo.dcac_target=both"], "algo.dcac_target"),
    (["algo=conservative_bpql", "algo.actor_key=delayed_state"], "algo.actor_key"),
])
def test_bad_dcac_settings_fail_at_start_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ": "):
        validate(_cfg(*overrides))


def test_dcac_fields_belong_to_dcac_alone():
    """A BPQL config refuses dcac_target, given on the command line or held by a saved config
    with another value than it had when every agent shared one schema; at that old value, a
    saved config loads without it."""
    with pytest.raises(ConfigError, match=r"algo\.dcac_target: "):
        validate(_cfg("algo=bpql", "+algo.dcac_target=rlrd"))
    cfg = _cfg("algo=bpql")
    with pytest.raises(ConfigError, match=r"algo\.dcac_target: "):
        validate({**cfg, "algo": {**cfg["algo"], "dcac_target": "rlrd"}})
    saved = validate({**cfg, "algo": {**cfg["algo"], "dcac_target": "paper", "kl_every": 1000}})
    assert not hasattr(saved.algo, "dcac_target")


def test_the_soft_update_moves_the_target_critics(tmp_path):
    from torchrl_delay.training.loop import Run, start_collector

    cfg = _cfg("algo=dcac", "env=pendulum", "delay.low=1", "delay.high=3",
               f"run_dir={tmp_path}", *TINY)
    run = Run(validate(cfg))
    batches = iter(start_collector(run))
    while len(run.buffer) < 60:
        run.writer.extend(next(batches))
    before = run.loss.target_value_network_params.clone()
    online = run.loss.value_network_params.clone()
    run.update(3)
    after = run.loss.target_value_network_params
    moved = [not torch.equal(a, b) for a, b in zip(before.values(True, True),
                                                   after.values(True, True), strict=True)]
    assert all(moved)
    assert not all(torch.equal(a, b) for a, b in zip(online.values(True, True),
                                                     run.loss.value_network_params.values(
                                                         True, True), strict=True))


def _segments(cfg: dict):
    """A Run trained over all its segments, as ``train`` does, for its buffer."""
    from torchrl_delay.training.loop import Run, run_segment

    run = Run(validate(cfg))
    while run.frames < cfg["total_frames"]:
        run_segment([run], {})
    return run


def test_no_slice_joins_episodes_across_segment_cuts(tmp_path):
    """Eight 50-frame segments: within one episode x_{i+1} is the stored next of x_i; across
    a cut (a reset) it is not. No sampled slice may show such a jump."""
    cfg = _cfg("algo=dcac", "env=pendulum", "delay.low=1", "delay.high=3",
               f"run_dir={tmp_path}", *TINY, "total_frames=400", "checkpoint_every=50",
               "frames_per_batch=25", "env.max_episode_steps=1000", "batch_size=256")
    run = _segments(cfg)
    checked = 0
    for _ in range(8):
        batch = run.buffer.sample()
        x, x_next = batch["delayed_state"], batch["next", "delayed_state"]
        mask = batch["collector", "mask"]
        for row in range(batch.shape[0]):
            for i in range(batch.shape[1] - 1):
                if mask[row, i + 1]:
                    assert torch.equal(x[row, i + 1], x_next[row, i]), (row, i)
                    checked += 1
    assert checked > 1000
    stored = run.buffer[:]
    cuts = stored["next", "truncated"].squeeze(-1) & ~stored["next", "terminated"].squeeze(-1)
    assert int(cuts.sum()) >= 7  # every segment's cut is stored as a truncation


def test_the_cut_transition_bootstraps_in_bpqls_target(tmp_path):
    cfg = _cfg("algo=conservative_bpql", "env=pendulum", "delay.high=3",
               f"run_dir={tmp_path}", *TINY, "total_frames=200", "checkpoint_every=50",
               "frames_per_batch=25", "env.max_episode_steps=1000")
    run = _segments(cfg)
    stored = run.buffer[:]
    cut = stored[stored["next", "truncated"].squeeze(-1)]
    assert cut.shape[0] >= 3 and not cut["next", "terminated"].any()
    run.loss.make_value_estimator(gamma=0.99)
    torch.manual_seed(0)
    as_stored = run.loss.qvalue_v2_loss(cut.clone())[1]["td_error"]
    ended = cut.clone()
    ended["next", "terminated"] = torch.ones_like(ended["next", "terminated"])
    torch.manual_seed(0)
    as_terminal = run.loss.qvalue_v2_loss(ended)[1]["td_error"]
    assert not torch.allclose(as_stored, as_terminal)
