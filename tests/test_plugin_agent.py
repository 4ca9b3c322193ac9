"""Agents defined outside the package (examples/td3_bpql, a loss of its own; examples/redq,
TorchRL's stock REDQLoss): registered from their own files, trained, killed and resumed,
evaluated and swept by the library's recipes, like ours."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_delay.training.config import ConfigError, validate

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "td3_bpql"
PLUGIN = ["-cd", "examples/td3_bpql/configs", "algo=conservative_td3_bpql"]
#: each example: (its folder, its algo file, a buffer its loss's checkpoint must hold)
EXAMPLES = {"td3_bpql": ("td3_bpql", "conservative_td3_bpql", "actor_calls"),
            "redq": ("redq", "conservative_redq", "target_entropy_buffer")}
TINY = ["total_frames=600", "frames_per_batch=50", "init_random_frames=50", "update_after=50",
        "batch_size=16", "hidden=[8]", "eval_every=200", "eval_episodes=1",
        "checkpoint_every=200", "env.max_episode_steps=40", "delay.low=1", "delay.high=3",
        "progress=false", "seed=3"]


def _recipe(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "recipes/train.py", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, check=check)


def _cfg(*overrides: str, example: Path = EXAMPLE) -> dict:
    """The composed config, its plugin path made absolute as the recipe makes it."""
    from omegaconf import open_dict

    from torchrl_delay.learners.registry import composed_plugin

    searchpath = f"hydra.searchpath=[file://{example / 'configs'}]"
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=[searchpath, *overrides], return_hydra_config=True)
    composed_plugin(cfg)
    with open_dict(cfg):
        del cfg["hydra"]
    return OmegaConf.to_container(cfg, resolve=True)


def test_adding_the_agent_touches_no_file_of_the_package():
    names = ("td3_bpql", "td3bpql", "conservative_redq", "redqconfig", "examples/")
    package = [p for p in (ROOT / "torchrl_delay").rglob("*.py")
               if any(name in p.read_text().lower() for name in names)]
    assert package == []


@pytest.mark.parametrize("example", sorted(EXAMPLES))
def test_the_plugin_trains_resumes_bitwise_and_evaluates_with_the_recipes(example, tmp_path):
    folder, algo, buffer = EXAMPLES[example]
    plugin = ["-cd", f"examples/{folder}/configs", f"algo={algo}"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    _recipe(*plugin, *TINY, f"run_dir={whole}")
    proc = subprocess.Popen([sys.executable, "recipes/train.py", *plugin, *TINY,
                             f"run_dir={killed}"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (killed / "checkpoint.pt").exists() and proc.poll() is None \
            and time.time() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (killed / "summary.json").exists()
    resumed = _recipe(*plugin, *TINY, f"run_dir={killed}")
    assert "resumed at" in resumed.stdout
    summaries = [json.loads((d / "summary.json").read_text()) for d in (whole, killed)]
    assert summaries[0]["frames"] == summaries[1]["frames"] == 600
    assert summaries[0]["updates"] == summaries[1]["updates"] > 0
    assert [e["mean"] for e in summaries[0]["evaluations"]] == [
        e["mean"] for e in summaries[1]["evaluations"]]
    states = [torch.load(d / "checkpoint.pt", weights_only=False)["loss"]["loss"]
              for d in (whole, killed)]
    assert states[0].keys() == states[1].keys() and buffer in states[0]
    for key in states[0]:
        assert torch.equal(states[0][key], states[1][key]), key
    config = json.loads((killed / "config.json").read_text())
    # the algo file names it relative to itself; the record holds the file it imported
    assert config["algo"]["plugin"] == str(ROOT / "examples" / folder / f"{folder}.py")
    evaluated = subprocess.run([sys.executable, "recipes/evaluate.py", str(killed),
                                "--episodes", "2"], cwd=ROOT, capture_output=True, text=True,
                               timeout=300, check=True)
    assert "mean" in evaluated.stdout


def test_the_critic_target_is_td3s_and_the_actor_steps_every_second_update():
    """The loss against TD3's equations written out on one batch: the target actor's action
    plus clipped noise, the smaller target twin, and the actor's term on every second call."""
    from torchrl_delay.training.builders import make_env, make_learner

    train = validate(_cfg(*PLUGIN[2:], *TINY, "algo.policy_noise=0.3", "algo.noise_clip=0.1"))
    env = make_env(train, 0)
    learner = make_learner(train, env)
    loss = learner.loss
    batch = env.rollout(20, learner.policy, break_when_any_done=False)
    low, high = loss.low, loss.high
    scale = float((high - low).max()) / 2
    torch.manual_seed(0)
    got = loss.critic_terms(batch)["loss_qvalue"]
    torch.manual_seed(0)
    nxt = batch["next"]
    with loss.target_actor_network_params.to_module(loss.actor_network):
        mu = loss.actor_network(nxt.select("augmented_state").clone())["action"]
    noise = (torch.randn_like(mu) * 0.3 * scale).clamp(-0.1 * scale, 0.1 * scale)
    action = (mu + noise).clamp(low, high)
    twins = []
    for params in (loss.target_qvalue_network_params, loss.qvalue_network_params):
        values = []
        for i in range(2):
            state = nxt if params is loss.target_qvalue_network_params else batch
            a = action if params is loss.target_qvalue_network_params else batch["action"]
            inputs = state.select("true_observation").clone().set("action", a)
            with params[i].to_module(loss.qvalue_network):
                values.append(loss.qvalue_network(inputs)["state_action_value"].squeeze(-1))
        twins.append(values)
    done = nxt["terminated"].squeeze(-1).float()
    target = nxt["reward"].squeeze(-1) + train.gamma * (1 - done) * torch.min(*twins[0])
    expected = sum(((q - target) ** 2).mean() for q in twins[1])
    torch.testing.assert_close(got, expected)
    assert [len(loss.actor_terms(batch).keys()) for _ in range(4)] == [0, 1, 0, 1]


@pytest.mark.parametrize(("override", "key"), [
    ("algo.plugin=examples/td3_bpql/nosuch.py", "algo.plugin"),
    ("algo.plugin=nosuch_module", "algo.plugin"),
    ("algo.learner=nosuch", "algo.learner"),
    ("algo.policy_delay=0", "algo.policy_delay"),
    ("algo.critic_key=observation", "algo.critic_key"),
    ("+algo.kl_every=5", "algo.kl_every"),
])
def test_a_bad_plugin_config_is_one_line_naming_the_key(override, key, tmp_path):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ": "):
        validate(_cfg(*PLUGIN[2:], override))
    result = _recipe(*PLUGIN, override, f"run_dir={tmp_path / 'run'}", check=False)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert result.stderr.startswith(f"error: {key}: ")
    assert not (tmp_path / "run").exists()


def test_its_seeds_are_refused_a_shared_process(tmp_path):
    tiny = [o for o in TINY if not o.startswith("seed=")]
    result = _recipe(*PLUGIN, *tiny, "seeds=[0,1]", f"runs_root={tmp_path}", check=False)
    assert result.returncode == 2 and "runs one seed per process" in result.stderr


@pytest.mark.parametrize("example", sorted(EXAMPLES))
def test_the_sweep_composes_its_benchmark_cell_from_the_agents_config_folder(example):
    folder, algo, _ = EXAMPLES[example]
    sys.path.insert(0, str(ROOT / "benchmarks" / "learning"))
    try:
        import suites
    finally:
        sys.path.pop(0)
    jobs = suites.suite_jobs(f"plugin_{folder}")
    assert {(j.overrides[1], j.stacks) for j in jobs} == {
        ("algo=conservative_bpql", True), (f"algo={algo}", False)}
    assert len(jobs) == 6
    theirs = [j for j in jobs if not j.stacks]
    assert suites.processes(theirs, 3) == [[j] for j in theirs]


def test_the_plugin_path_is_relative_to_the_algo_file_from_any_directory(tmp_path):
    """An agent's folder copied elsewhere: its algo file's relative plugin path is found
    beside that file, whatever the working directory; one the command line gives is the
    working directory's."""
    import shutil

    copy = tmp_path / "agent"
    shutil.copytree(EXAMPLE, copy)
    algo_file = copy / "configs" / "algo" / "conservative_td3_bpql.yaml"
    algo_file.write_text("".join(line for line in algo_file.read_text().splitlines(True)
                                 if not line.startswith("policy_delay:")))  # its default
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    run = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), "-cd",
                          str(copy / "configs"), "algo=conservative_td3_bpql", *TINY,
                          f"run_dir={tmp_path / 'run'}"], cwd=elsewhere, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["algo"]["plugin"] == str(copy / "td3_bpql.py")
    assert config["algo"]["policy_delay"] == 2  # recorded, though the file leaves it out
    with (copy / "td3_bpql.py").open("a") as handle:  # the plug-in changes after training
        handle.write("\n# changed\n")
    evaluated = subprocess.run([sys.executable, str(ROOT / "recipes" / "evaluate.py"),
                                str(tmp_path / "run"), "--episodes", "1"], cwd=elsewhere,
                               capture_output=True, text=True, timeout=300)
    assert evaluated.returncode == 0
    assert "warning: algo.plugin" in evaluated.stderr and "differs from the file" in \
        evaluated.stderr
    given = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), "-cd",
                            str(copy / "configs"), "algo=conservative_td3_bpql",
                            "algo.plugin=td3_bpql.py", *TINY, f"run_dir={tmp_path / 'other'}"],
                           cwd=elsewhere, capture_output=True, text=True, timeout=600)
    assert given.returncode == 2
    assert given.stderr.startswith(f"error: algo.plugin: got '{elsewhere / 'td3_bpql.py'}'")


def test_a_missing_algo_file_or_name_is_one_line_naming_it(tmp_path):
    """An algo option that is no file lists the files of the -cd folder too; an algo file
    without the name the run folder is named after says which key is missing."""
    missing = _recipe("-cd", "examples/redq/configs", "algo=nosuch", *TINY, check=False)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    assert "conservative_redq" in missing.stderr and "conservative_bpql" in missing.stderr
    configs = tmp_path / "configs" / "algo"
    configs.mkdir(parents=True)
    text = (ROOT / "examples" / "redq" / "configs" / "algo" / "conservative_redq.yaml")
    lines = [line for line in text.read_text().splitlines(True) if not line.startswith("name:")]
    (configs / "noname.yaml").write_text("".join(lines).replace(
        "../../redq.py", str(ROOT / "examples" / "redq" / "redq.py")))
    noname = _recipe("-cd", str(tmp_path / "configs"), "algo=noname", *TINY,
                     f"runs_root={tmp_path / 'runs'}", check=False)
    assert noname.returncode == 2 and noname.stderr.count("\n") == 1, noname.stderr
    assert noname.stderr.startswith("error: run_dir: ") and "algo.name" in noname.stderr
    assert not (tmp_path / "runs").exists()
