"""The paper's other agents as train-recipe configs: freeze, delayed-SAC (both views), state
augmentation-MLP, normal-BPQL and the quantile cut-off."""

from __future__ import annotations

import json

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from test_training import ROOT, TINY
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_delay import check_policy_keys
from torchrl_delay.training import ConfigError, train, validate
from torchrl_delay.training.builders import make_env, make_learner, transforms_of
from torchrl_delay.training.config import delay_process
from torchrl_delay.transforms import DelayedObservation

NEW_AGENTS = ["freeze_bpql", "state_augmentation_mlp", "normal_bpql", "delayed_sac_normal",
              "delayed_sac_conservative", "conservative_bpql_quantile"]
UNIFORM_1_5 = ["delay.low=1", "delay.high=5"]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)


@pytest.mark.parametrize("algo", NEW_AGENTS)
def test_each_agent_trains_and_reports_what_its_rule_counts(algo, tmp_path):
    delay = ["delay=lognormal"] if algo == "conservative_bpql_quantile" else UNIFORM_1_5
    cfg = _cfg(f"algo={algo}", f"run_dir={tmp_path}", *delay, *TINY)
    summary = train(cfg)
    replay = summary["replay"]
    assert summary["finished"] and summary["updates"] > 0
    assert replay["collected"] == replay["written"] + replay["excluded"] + replay["pending"]
    assert replay["excluded"] > 0  # steps without a usable state are not learned from
    logged = {p.stem for p in (tmp_path / "logs").rglob("*.csv")}
    if algo.startswith("delayed_sac"):
        assert {"loss_model", "model_error"} <= logged
    if algo == "freeze_bpql":
        assert summary["frozen_steps"] > 0  # {1..5} exceeds max length 3 often
    if algo == "conservative_bpql_quantile":
        assert summary["late_states"] > 0  # the tail beyond the 0.95 quantile
    assert (tmp_path / "policy.pt").exists()


def test_the_age_feature_is_x_t_then_its_age():
    cfg = _cfg("algo=state_augmentation_mlp", *UNIFORM_1_5, *TINY)
    env = make_env(validate(cfg), 0)
    data = env.rollout(30)
    aged = data["augmented_state_with_age"]
    torch.testing.assert_close(aged[..., :-1], data["augmented_state"])
    assert aged[..., -1].tolist() == data["state_age"].squeeze(-1).float().tolist()
    assert env.observation_spec["augmented_state_with_age"].shape[-1] == 4 + 5 * 1 + 1


@pytest.mark.parametrize("algo", ["state_augmentation_mlp", "normal_bpql", "freeze_bpql",
                                  "delayed_sac_normal", "delayed_sac_conservative"])
def test_no_true_state_key_reaches_the_policy(algo):
    cfg = _cfg(f"algo={algo}", *UNIFORM_1_5, *TINY)
    spec = validate(cfg)
    env = make_env(spec, 0)
    learner = make_learner(spec, env)
    check_policy_keys(learner.policy, env)  # raises on a true-state key
    data = env.rollout(20, learner.policy, break_when_any_done=False)
    usable = torch.nonzero(~data["delay_warmup"].squeeze(-1))[:, 0]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        step = data[int(usable[-1])].clone()
        before = learner.policy(step.clone())["action"]
        step["true_observation"] = torch.randn_like(step["true_observation"]) * 100
        after = learner.policy(step)["action"]
    torch.testing.assert_close(before, after)
    if algo == "state_augmentation_mlp":  # the oracle critic reads the true state
        assert "true_observation" in learner.loss.qvalue_network.in_keys


def test_views_build_the_rules_they_name():
    cfg = _cfg("algo=freeze_bpql", *UNIFORM_1_5, *TINY)
    (transform,) = [t for t in transforms_of(make_env(validate(cfg), 0))
                    if isinstance(t, DelayedObservation)]
    assert transform.rule.name == "freeze" and transform.rule.max_length == 3
    assert transform.rule.timely == 1  # the minimum delay of {1..5}
    for q in (0.9, 0.99):
        cfg = _cfg("algo=conservative_bpql_quantile", f"algo.max_delay_quantile={q}",
                   "delay=lognormal", *TINY)
        (transform,) = [t for t in transforms_of(make_env(validate(cfg), 0))
                        if isinstance(t, DelayedObservation)]
        process = delay_process(cfg["delay"])
        assert transform.max_delay == process.quantile(q) < process.max_delay
        assert transform.rule.late == "reuse" and cfg["algo"]["name"] == f"conservative_bpql_q{q}"
    cfg = _cfg("algo=state_augmentation_mlp", *UNIFORM_1_5, *TINY)
    (transform,) = [t for t in transforms_of(make_env(validate(cfg), 0))
                    if isinstance(t, DelayedObservation)]
    assert transform.rule.name == "latest"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo=freeze_bpql", "algo.freeze_length=-1"], "algo.freeze_length"),
        (["algo=freeze_bpql", "algo.freeze_length=null"], "algo.freeze_length"),
        (["algo=conservative_bpql_quantile", "algo.max_delay_quantile=1.5"],
         "algo.max_delay_quantile"),
        (["algo=normal_bpql", "algo.max_delay_quantile=0.9"], "algo.max_delay_quantile"),
        (["algo=delayed_sac_normal", "algo.view=latest"], "algo.view"),
        (["algo=bpql", "algo.freeze_length=2"], "algo.freeze_length"),
    ],
)
def test_bad_agent_settings_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(_cfg(*overrides, *TINY))


def test_a_saved_delayed_sac_policy_evaluates(tmp_path):
    from torchrl_delay.training.evaluation import evaluate_saved_policy

    cfg = _cfg("algo=delayed_sac_conservative", f"run_dir={tmp_path}", *UNIFORM_1_5, *TINY)
    train(cfg)
    saved = torch.load(tmp_path / "policy.pt", weights_only=False)
    assert any(k.startswith("model.") for k in saved["policy"])  # the model travels along
    returns = evaluate_saved_policy(tmp_path, episodes=2)
    assert len(returns) == 2
    assert json.loads((tmp_path / "summary.json").read_text())["finished"]
