"""The SAC family's shared choices: weight initialisation, temperature loss, update order."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import RandomPolicy

from torchrl_delay.models import make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss, SACFamilyLoss, initialise_
from torchrl_delay.training import ConfigError, validate
from torchrl_delay.training.builders import make_env, make_learner
from torchrl_delay.training.loop import Run
from torchrl_delay.training.updates import LossUpdate

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "frames_per_batch=50", "init_random_frames=50", "update_after=50", "batch_size=16",
    "hidden=[8,8]", "env.max_episode_steps=40", "logger=none", "progress=false",
]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=[*TINY, *overrides]),
                                      resolve=True)


def _is_orthogonal(weight: torch.Tensor) -> bool:
    """Orthonormal rows (wide matrix) or columns (tall matrix)."""
    gram = weight @ weight.T if weight.shape[0] <= weight.shape[1] else weight.T @ weight
    return torch.allclose(gram, torch.eye(gram.shape[0]), atol=1e-5)


def _networks(loss) -> dict[str, list[tuple[torch.Tensor, torch.Tensor]]]:
    """(weight, bias) of every linear layer: the actor, each critic, each target critic."""
    def layers(params, index=None):
        flat = dict(params.items(True, True))
        names = sorted({key[:-1] for key in flat if key[-1] == "weight"})
        pick = (lambda t: t) if index is None else (lambda t: t[index])
        return [(pick(flat[(*n, "weight")]).detach(), pick(flat[(*n, "bias")]).detach())
                for n in names]

    nets = {"actor": layers(loss.actor_network_params)}
    for i in range(2):
        nets[f"critic{i}"] = layers(loss.qvalue_network_params, i)
        nets[f"target{i}"] = layers(loss.target_qvalue_network_params, i)
    return nets


@pytest.mark.parametrize("algo", ["bpql", "sac", "conservative_sac", "normal_bpql"])
def test_orthogonal_init_reaches_the_actor_both_critics_and_their_targets(algo):
    cfg = _cfg(f"algo={algo}", "init=orthogonal")
    env = make_env(validate(cfg), 0)
    nets = _networks(make_learner(validate(cfg), env).loss)
    for name, layers in nets.items():
        assert len(layers) == 3, name
        for depth, (weight, bias) in enumerate(layers):
            assert _is_orthogonal(weight), f"{name} layer {depth}"
            assert torch.count_nonzero(bias) == 0, f"{name} layer {depth}"
    for i in range(2):  # targets are copies; the twins are drawn independently
        for (w, b), (tw, tb) in zip(nets[f"critic{i}"], nets[f"target{i}"], strict=True):
            assert torch.equal(w, tw) and torch.equal(b, tb)
    assert not torch.equal(nets["critic0"][0][0], nets["critic1"][0][0])


def test_default_init_is_not_orthogonal_and_keeps_torchrls_stacked_critics():
    """The check above can fail: PyTorch's default (and TorchRL's resampling of the twins
    between the original's min and max) gives neither orthogonal weights nor zero biases."""
    cfg = _cfg("algo=bpql", "init=default")
    env = make_env(validate(cfg), 0)
    nets = _networks(make_learner(validate(cfg), env).loss)
    for name in ("actor", "critic0", "critic1"):
        weight, bias = nets[name][1]
        assert not _is_orthogonal(weight) and torch.count_nonzero(bias) > 0, name


def test_orthogonal_init_before_the_loss_would_be_resampled_away():
    """Why :func:`initialise_` takes the loss: an orthogonal critic handed to SACLoss comes
    out uniform between its extremes (TorchRL stacks and resamples the twins)."""
    spec = Bounded(-torch.ones(2), torch.ones(2), shape=(2,))
    actor = make_actor("augmented_state", 7, spec, hidden=(16, 16))
    critic = make_qvalue(["true_observation"], 5, hidden=(16, 16))
    from torchrl_delay.objectives.initialisation import orthogonal_linear_

    orthogonal_linear_(critic)
    loss = BPQLLoss(actor, critic)
    hidden = loss.qvalue_network_params.get(("module", "net", "2", "weight")).detach()
    assert not _is_orthogonal(hidden[0])
    initialise_(loss, "orthogonal")
    hidden = loss.qvalue_network_params.get(("module", "net", "2", "weight")).detach()
    assert _is_orthogonal(hidden[0]) and _is_orthogonal(hidden[1])


def _sac_batch(batch: int = 5) -> TensorDict:
    g = torch.Generator().manual_seed(3)
    return TensorDict({
        "observation": torch.randn(batch, 3, generator=g),
        "action": torch.rand(batch, 2, generator=g) * 2 - 1,
        "next": {"observation": torch.randn(batch, 3, generator=g),
                 "reward": torch.randn(batch, 1, generator=g),
                 "terminated": torch.zeros(batch, 1, dtype=torch.bool),
                 "truncated": torch.zeros(batch, 1, dtype=torch.bool),
                 "done": torch.zeros(batch, 1, dtype=torch.bool)},
    }, [batch])


def _bpql_batch(batch: int = 5) -> TensorDict:
    td = _sac_batch(batch)
    g = torch.Generator().manual_seed(4)
    for root in (td, td["next"]):
        root["true_observation"] = root["observation"]
        root["augmented_state"] = torch.randn(batch, 7, generator=g)
    return td


def _temperature_losses(form: str, alpha: float):
    spec = Bounded(-torch.ones(2), torch.ones(2), shape=(2,))
    torch.manual_seed(0)
    bpql = [BPQLLoss(make_actor("augmented_state", 7, spec, hidden=(8,)),
                     make_qvalue(["true_observation"], 5, hidden=(8,)),
                     alpha_init=alpha, temperature_loss=form, action_spec=spec)]
    sac = SACFamilyLoss(make_actor("observation", 3, spec, hidden=(8,)),
                             make_qvalue(["observation"], 5, hidden=(8,)),
                             alpha_init=alpha, temperature_loss=form, loss_function="l2",
                             action_spec=spec)
    return [(loss, _bpql_batch()) for loss in bpql] + [(sac, _sac_batch())]


@pytest.mark.parametrize("alpha", [1.0, 0.3])
@pytest.mark.parametrize("form", ["log_alpha", "alpha"])
def test_temperature_loss_and_its_gradient_match_the_hand_written_form(form, alpha):
    """log_alpha: L = -log α (mean log π + H̄); alpha: L = -α (mean log π + H̄), H̄ = -dim A.
    The gradients in log α are -(mean log π + H̄) and -α (mean log π + H̄)."""
    for loss, td in _temperature_losses(form, alpha):
        loss.make_value_estimator(gamma=0.9)
        out = loss(td)
        mean_log_prob = -out["entropy"]  # entropy = -mean log π(ã | x), ã the actor's sample
        shortfall = (mean_log_prob + (-2.0)).detach()
        log_alpha = torch.tensor(alpha).log()
        expected = -(log_alpha if form == "log_alpha" else torch.tensor(alpha)) * shortfall
        torch.testing.assert_close(out["loss_alpha"], expected, rtol=1e-5, atol=1e-6)
        (grad,) = torch.autograd.grad(out["loss_alpha"], loss.log_alpha)
        expected_grad = -shortfall * (1.0 if form == "log_alpha" else alpha)
        torch.testing.assert_close(grad.reshape(()), expected_grad, rtol=1e-5, atol=1e-6)
        assert out["alpha"].item() == pytest.approx(alpha)


@pytest.mark.parametrize(("key", "value"), [("temperature_loss", "exp"), ("init", "xavier"),
                                            ("update_order", "critic_first")])
def test_a_bad_choice_fails_at_start_naming_the_key_and_the_allowed_values(key, value):
    with pytest.raises(ConfigError, match=rf"{key}: got '{value}'; allowed: "):
        validate(_cfg(f"{key}={value}"))
    with pytest.raises(ValueError, match="temperature_loss: got 'exp'; allowed: log_alpha, alpha"):
        SACFamilyLoss(make_actor("observation", 3, Bounded(-1, 1, (2,))),
                           make_qvalue(["observation"], 5), temperature_loss="exp")


def _filled_run(tmp_path: Path, order: str, algo: str = "bpql") -> tuple[Run, TensorDict]:
    run = Run(validate(_cfg(f"algo={algo}", f"update_order={order}",
                            f"run_dir={tmp_path / order}")))
    run.writer.extend(run.env.rollout(60, RandomPolicy(run.env.full_action_spec),
                                      break_when_any_done=False))
    run.writer.flush()
    batch = run.buffer.sample().clone()
    run.buffer.sample = lambda: batch  # the same batch for the run and the reference
    return run, batch


def _first_adam_step(param: torch.Tensor, grad: torch.Tensor, lr: float) -> torch.Tensor:
    """Adam's first step: the bias-corrected moments are g and g², so Δ = -lr g / (|g| + ε)."""
    return param - lr * grad / (grad.abs() + 1e-8)


@pytest.mark.parametrize("algo", ["bpql", "sac", "delayed_sac_conservative"])
def test_sequential_order_steps_the_critic_first_then_the_actor_on_the_new_critic(algo,
                                                                                  tmp_path):
    """The gradients each optimiser step receives, against a reference written with
    TorchRL's own terms: the critic's first (it draws a'), then the actor's and the
    temperature's (they draw ã) on the critic after its Adam step."""
    run, batch = _filled_run(tmp_path, "sequential", algo)
    loss, lr = run.loss, run.train.lr
    critic = list(loss.qvalue_network_params.values(True, True))
    actor = [*loss.actor_network_params.values(True, True), loss.log_alpha]
    before = [p.detach().clone() for p in critic]

    def actor_grads() -> list[torch.Tensor]:
        loss_actor, metadata = loss.actor_loss(batch)
        loss_alpha = loss._alpha_loss(metadata["log_prob"]).mean()
        return list(torch.autograd.grad(loss_actor + loss_alpha, actor))

    torch.manual_seed(11)
    critic_grads = torch.autograd.grad(loss.qvalue_v2_loss(batch)[0], critic)
    rng = torch.get_rng_state()
    on_old_critic = actor_grads()  # what a joint step would give the actor
    torch.set_rng_state(rng)
    with torch.no_grad():
        for p, g in zip(critic, critic_grads, strict=True):
            p.copy_(_first_adam_step(p, g, lr))
    on_new_critic = actor_grads()
    with torch.no_grad():
        for p, old in zip(critic, before, strict=True):
            p.copy_(old)
    assert not all(torch.allclose(a, b) for a, b in
                   zip(on_old_critic, on_new_critic, strict=True))  # the orders differ

    received = []
    step = run.optimizer.step

    def recording_step():
        received.append({id(p): p.grad.clone() for group in run.optimizer.param_groups
                         for p in group["params"] if p.grad is not None})
        step()

    run.optimizer.step = recording_step
    torch.manual_seed(11)
    LossUpdate(run).step(1)  # the loss path (delayed-SAC's own; the SAC family's oracle)
    assert len(received) == 2
    assert not {id(p) for p in actor} & set(received[0])  # the first step: critic (model)
    assert not {id(p) for p in critic} & set(received[1])  # the second: actor and α
    for p, g in zip(critic, critic_grads, strict=True):
        torch.testing.assert_close(received[0][id(p)], g, rtol=1e-5, atol=1e-7)
    for p, g in zip(actor, on_new_critic, strict=True):
        torch.testing.assert_close(received[1][id(p)], g, rtol=1e-5, atol=1e-7)


CHOICES = ("init", "alpha_init", "temperature_loss", "update_order")


def test_the_learner_choice_files_hold_table4s_and_bpql_codes_choices():
    """configs/learner: table4 is the paper's Table 4 (TorchRL's conventions), bpql_code the
    train defaults; an experiment picks one instead of writing the four keys again."""

    table4 = _cfg("+learner=table4")
    assert {k: table4[k] for k in CHOICES} == {"init": "default", "alpha_init": 0.2,
                                                "temperature_loss": "log_alpha",
                                                "update_order": "joint"}
    code = _cfg("+learner=bpql_code")
    defaults = validate(_cfg())  # the train defaults, with BPQL's own update order
    assert {k: code[k] for k in CHOICES} == {k: getattr(defaults, k) for k in CHOICES}
    for path in sorted((ROOT / "configs" / "experiment").glob("*.yaml")):
        written = {line.split(":")[0] for line in path.read_text().splitlines()
                   if "${variants." not in line}  # the ablation's variants are its subject
        assert not written & set(CHOICES), f"{path.name} writes the learner choices out"


def test_every_dcac_benchmark_cell_trains_on_its_authors_codes_temperature_and_step():
    """DC/AC's code fixes α at 0.2 and takes one summed step from PyTorch's default init; a
    DC/AC experiment that sets fixed_alpha on the train defaults (α₀ = 1) would fix α at 1."""
    experiments = [path.stem for path in sorted((ROOT / "configs" / "experiment").glob("*.yaml"))
                   if "override /algo: dcac" in path.read_text()]
    assert {"bench_dcac_half_cheetah", "bench_falls_dcac"} <= set(experiments)
    # the one cell on the library's defaults, beside conservative-BPQL's on the same choices
    same_choices = {"bench_falls_dcac_defaults"}
    assert same_choices <= set(experiments)
    for name in experiments:
        cfg = _cfg(f"experiment={name}")
        assert cfg["algo"]["name"] == "dcac", name
        choices = (cfg["fixed_alpha"], cfg["alpha_init"], validate(cfg).update_order,
                   cfg["init"])
        if name in same_choices:
            assert choices == (False, 1.0, "sequential", "orthogonal"), name
        else:
            assert choices == (True, 0.2, "joint", "default"), name
