"""A run folder's record tells the truth: a resume or re-run that would train something else
is refused naming each key, nothing is written into a folder this process does not own,
damaged files are one line naming them, and refusals leave no folders behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_delay.training import ConfigError, loop, train
from torchrl_delay.training.evaluation import evaluate_saved_policy
from torchrl_delay.training.records import (
    RecordError,
    check_same_run,
    code_changes,
    code_record,
    config_differences,
    environment,
)
from torchrl_delay.training.run_lock import hold_run_lock

ROOT = Path(__file__).resolve().parents[1]
TINY = ["total_frames=100", "frames_per_batch=50", "init_random_frames=50", "update_after=50",
        "batch_size=16", "hidden=[8]", "eval_every=50", "eval_episodes=1",
        "checkpoint_every=50", "env.max_episode_steps=40", "logger=csv", "progress=false",
        "threads=1", "lr=0.001"]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=[*TINY, *overrides]),
                                      resolve=True)


def _recipe(*args: str, script: str = "train.py") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "recipes" / script), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("records") / "run"
    train(_cfg(f"run_dir={run_dir}"))
    return run_dir


def _killed_copy(finished: Path, tmp_path: Path) -> Path:
    """The finished run as a kill after its last checkpoint leaves it."""
    import shutil

    run_dir = tmp_path / "killed"
    shutil.copytree(finished, run_dir)
    (run_dir / "summary.json").unlink()
    (run_dir / "policy.pt").unlink()
    return run_dir


# --- resumes and re-runs ---------------------------------------------------------------------

def test_differences_are_dotted_keys_with_both_values_and_neutral_keys_are_not_compared():
    old = {"lr": 1e-3, "algo": {"name": "a", "view": "x"}, "progress": True, "threads": 1}
    new = {"lr": 0.05, "algo": {"name": "a", "view": "y"}, "progress": False, "threads": 2}
    assert config_differences(old, new) == [("algo.view", "x", "y"), ("lr", 1e-3, 0.05)]
    with pytest.raises(ConfigError, match=r"lr: 0.001 recorded, 0.05 asked"):
        check_same_run(old, new, run_dir=Path("r"), frames=0, finished=False)


@pytest.mark.parametrize(("override", "message"), [
    ("lr=0.05", r"lr: 0.001 recorded, 0.05 asked"),
    ("hidden=[32,32]", r"hidden: \[8\] recorded, \[32, 32\] asked"),
    ("total_frames=50", r"total_frames below the 100 frames it has trained"),
])
def test_a_resume_with_other_training_values_is_refused_and_writes_nothing(
        finished, tmp_path, override, message):
    run_dir = _killed_copy(finished, tmp_path)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    with pytest.raises(ConfigError, match=message):
        train(_cfg(f"run_dir={run_dir}", override))
    after = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    assert after == before


def test_a_larger_total_frames_extends_a_killed_run_and_says_so(finished, tmp_path, capsys):
    run_dir = _killed_copy(finished, tmp_path)
    summary = train(_cfg(f"run_dir={run_dir}", "total_frames=150", "progress=false"))
    assert summary["frames"] == 150
    assert ("total_frames 100 -> 150: the run is extended; it has 100 frames and stops at 150"
            in capsys.readouterr().out)
    assert json.loads((run_dir / "config.json").read_text())["total_frames"] == 150


def test_a_finished_run_asked_for_other_values_says_what_differs(finished):
    with pytest.raises(ConfigError, match=r"it finished with other values \(lr: 0.001 "
                                          r"recorded, 0.1 asked; total_frames: 100 recorded"):
        train(_cfg(f"run_dir={finished}", "total_frames=150", "lr=0.1"))
    assert train(_cfg(f"run_dir={finished}", "progress=true"))["frames"] == 100  # neutral


def test_a_refused_or_skipped_recipe_writes_nothing_into_the_run_folder(finished, tmp_path):
    run_dir = _killed_copy(finished, tmp_path)
    files = sorted(p.relative_to(run_dir) for p in run_dir.rglob("*"))
    with hold_run_lock(run_dir):  # another process trains it
        out = _recipe(f"run_dir={run_dir}", *TINY, "lr=0.5", "batch_size=64")
    assert out.returncode == 2 and "being trained by another process" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = _recipe(f"run_dir={finished}", *TINY, "total_frames=3000", "lr=0.1")
    assert out.returncode == 2 and "lr: 0.001 recorded, 0.1 asked" in out.stderr
    assert sorted(p.relative_to(run_dir) for p in run_dir.rglob("*")) == files
    assert not (run_dir / ".hydra").exists() and not (finished / ".hydra").exists()


def test_a_resume_on_other_code_says_so_and_records_each_stretch(
        finished, tmp_path, capsys, monkeypatch):
    run_dir = _killed_copy(finished, tmp_path)
    (stretch,) = torch.load(run_dir / "checkpoint.pt", weights_only=False)["code_history"]
    assert stretch["from_frames"] == 0 and stretch["git_commit"] == code_record({})[
        "git_commit"] and stretch["environment"]["versions"] == environment()["versions"]
    train(_cfg(f"run_dir={_killed_copy(finished, tmp_path / 'same')}"))  # the same code
    assert "other code" not in capsys.readouterr().out
    other = {"git_commit": "0123abc", "environment": {
        **environment(), "versions": {**environment()["versions"], "torch": "9.9.9"}}}
    monkeypatch.setattr(loop, "code_record", lambda cfg: other)
    summary = train(_cfg(f"run_dir={run_dir}", "total_frames=150"))
    out = capsys.readouterr().out
    torch_version = stretch["environment"]["versions"]["torch"]
    assert f"{run_dir}: resumed on other code than its last stretch of training (git_commit: " \
           f"{stretch['git_commit']} -> 0123abc; torch: {torch_version} -> 9.9.9)" in out
    config = json.loads((run_dir / "config.json").read_text())
    for history in (summary["code_history"], config["code_history"]):
        assert [(s["from_frames"], s["git_commit"]) for s in history] == [
            (0, stretch["git_commit"]), (100, "0123abc")]
    assert config["git_commit"] == summary["git_commit"] == "0123abc"


def test_code_changes_name_the_commit_versions_cpu_and_the_plugins_source(tmp_path):
    plugin = tmp_path / "agent.py"
    plugin.write_text("X = 1\n")
    cfg = {"algo": {"plugin": str(plugin)}}
    before = code_record(cfg)
    assert before["plugin"]["file"] == str(plugin.resolve())
    assert code_changes(before, code_record(cfg)) == []
    plugin.write_text("X = 2\n")
    (change,) = code_changes(before, code_record(cfg))
    assert change.startswith(f"algo.plugin {plugin}: sha256 {before['plugin']['sha256'][:12]} ->")
    moved = {**before, "environment": {**before["environment"], "cpu": "another CPU"}}
    assert code_changes(before, moved) == [f"cpu: {before['environment']['cpu']} -> another CPU"]
    assert code_changes(before, moved, ignore=("cpu", "python")) == []
    assert "plugin" not in code_record({"algo": {"plugin": None}})


def test_the_recipe_records_its_hydra_files_when_it_trains(tmp_path):
    run_dir = tmp_path / "run"
    out = _recipe(f"run_dir={run_dir}", *TINY, "total_frames=50", "eval_every=50")
    assert out.returncode == 0, out.stderr
    assert "total_frames=50" in (run_dir / ".hydra" / "overrides.yaml").read_text()
    assert "total_frames: 50" in (run_dir / ".hydra" / "config.yaml").read_text()
    assert not (tmp_path / ".hydra").exists() and not (ROOT / ".hydra").exists()


# --- configs that cannot learn ---------------------------------------------------------------

@pytest.mark.parametrize(("overrides", "key"), [
    (["buffer_size=10", "batch_size=32"], "batch_size: got 32; allowed: at most buffer_size"),
    (["delay.high=10000", "env.max_episode_steps=1000"], "delay: got 'uniform0-10000"),
    (["delay.high=40"], r"Δmax below env.max_episode_steps \(40\)"),
])
def test_configs_that_cannot_learn_are_refused_at_start(tmp_path, overrides, key):
    with pytest.raises(ConfigError, match=key):
        train(_cfg(f"run_dir={tmp_path / 'run'}", *overrides))
    assert not (tmp_path / "run").exists()


# --- damaged and foreign files ---------------------------------------------------------------

@pytest.mark.parametrize("content", [b"", b"garbage", b"PK\x03\x04truncated"])
def test_a_damaged_checkpoint_is_one_line_naming_it(finished, tmp_path, content):
    run_dir = _killed_copy(finished, tmp_path)
    (run_dir / "checkpoint.pt").write_bytes(content)
    with pytest.raises(RecordError, match=r"checkpoint.pt: not a readable checkpoint .*delete "
                                          r"it to train the run from the start"):
        train(_cfg(f"run_dir={run_dir}"))


def test_a_damaged_summary_is_one_line_naming_it(finished, tmp_path):
    import shutil

    run_dir = tmp_path / "copy"
    shutil.copytree(finished, run_dir)
    (run_dir / "summary.json").write_text('{"finished": tr')
    with pytest.raises(RecordError, match=r"summary.json: not readable as JSON"):
        train(_cfg(f"run_dir={run_dir}"))


def test_evaluate_names_a_damaged_or_foreign_policy_and_a_missing_folder(finished, tmp_path):
    import shutil

    run_dir = tmp_path / "copy"
    shutil.copytree(finished, run_dir)
    (run_dir / "policy.pt").write_bytes(b"\x80\x04garbage")
    with pytest.raises(RecordError, match=r"policy.pt: not a readable policy file"):
        evaluate_saved_policy(run_dir, episodes=1)
    saved = torch.load(finished / "policy.pt", weights_only=False)
    saved["config"] = {**saved["config"], "env": {**saved["config"]["env"],
                                                  "id": "HalfCheetah-v5", "name": "half_cheetah"}}
    torch.save(saved, run_dir / "policy.pt")
    with pytest.raises(RecordError, match=r"env.id: 'InvertedPendulum-v5' in config.json, "
                                          r"'HalfCheetah-v5' in policy.pt"):
        evaluate_saved_policy(run_dir, episodes=1)
    out = _recipe(str(run_dir), script="evaluate.py")
    assert out.returncode == 2 and "copied from another run" in out.stderr
    assert "Traceback" not in out.stderr
    out = _recipe(str(tmp_path / "nowhere"), script="evaluate.py")
    assert out.returncode == 2 and "no such folder" in out.stderr


# --- refusals leave nothing behind ----------------------------------------------------------

@pytest.mark.parametrize(("args", "message"), [
    (["seeds=[0,1]", "seed=3"], "seed: got 'seed=3' beside seeds=[0, 1]"),
    (["seeds=[0,1]", "algo=random"], "seeds: algo 'random'"),
    (["algo=bpql_schema"], "algo: got 'bpql_schema'; allowed: bpql, "),  # a bare schema
    (["lr=-1"], "lr: got -1.0; allowed: a number > 0"),
])
def test_a_refusal_is_one_line_and_leaves_no_folder(tmp_path, args, message):
    root = tmp_path / "runs"
    out = _recipe(f"runs_root={root}", *args)
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not root.exists()


def test_an_unwritable_runs_root_is_one_line_naming_the_path(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = _recipe(f"runs_root={blocker / 'runs'}", *TINY)
    assert out.returncode == 2 and f"run_dir: cannot create {blocker}" in out.stderr


# --- what a record says it ran on ------------------------------------------------------------

def test_every_run_folder_records_the_versions_and_the_cpu(finished):
    env = environment()
    assert set(env["versions"]) == {"torch", "torchrl", "tensordict", "gymnasium", "mujoco",
                                    "numpy"}
    assert all(env["versions"].values()) and env["cpu"]
    for name in ("config.json", "summary.json"):
        recorded = json.loads((finished / name).read_text())["environment"]
        assert recorded["versions"] == env["versions"] and recorded["cpu"] == env["cpu"]


@pytest.mark.parametrize("write", ["json", "torch"])
def test_atomic_writes_reach_the_disk_before_the_rename(tmp_path, monkeypatch, write):
    """Both writers fsync the temporary file, then rename it over the target."""
    import os

    from torchrl_delay.training import checkpoint

    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(checkpoint.os, "fsync",
                        lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(checkpoint.os, "replace",
                        lambda a, b: (events.append("replace"), real_replace(a, b))[1])
    path = tmp_path / "out"
    if write == "json":
        checkpoint.atomic_write_json({"a": 1}, path)
        assert json.loads(path.read_text()) == {"a": 1}
    else:
        checkpoint.atomic_save({"a": 1}, path)
        assert checkpoint.load(path) == {"a": 1}
    assert events == ["fsync", "replace"] and not (tmp_path / "out.tmp").exists()
