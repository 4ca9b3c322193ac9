"""K seeds in one process (``seeds=[...]``): each seed is its single-seed run, resumably."""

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

from torchrl_delay.training import ConfigError, train, train_seeds, validate
from torchrl_delay.training.checkpoint import load
from torchrl_delay.training.many_seeds import configs_for_seeds

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "frames_per_batch=50", "init_random_frames=50", "update_after=50", "batch_size=16",
    "hidden=[8,8]", "env.max_episode_steps=40", "eval_episodes=2", "logger=csv",
    "progress=false", "threads=1", "total_frames=600", "checkpoint_every=200",
    "eval_every=200",
]
#: after 550 updates of 8x8 networks, seed k of a K-seed run is within this of its
#: single-seed run (measured: at most 6e-7; only the batched products' summation order
#: differs)
PARAM_TOLERANCE = 1e-5


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=[*TINY, *overrides]),
                                      resolve=True)


def _params(run_dir: Path) -> dict[str, torch.Tensor]:
    return load(run_dir / "checkpoint.pt")["loss"]["loss"]


def _max_difference(a: dict, b: dict) -> float:
    assert a.keys() == b.keys() and len(a) > 0
    return max(float((a[k].float() - b[k].float()).abs().max()) for k in a)


@pytest.mark.parametrize(("algo", "order"), [("conservative_bpql", "sequential"),
                                             ("sac", "joint"), ("normal_bpql", "joint"),
                                             ("dcac", "joint"), ("dcac", "sequential")])
def test_seed_k_of_a_k_seed_run_is_its_single_seed_run(algo, order, tmp_path):
    env = "env=pendulum" if algo == "sac" else "env=inverted_pendulum"
    dcac = ["delay.low=1", "fixed_alpha=true"] if order == "joint" else ["delay.low=1"]
    base = _cfg(f"algo={algo}", env, f"update_order={order}",
                *(dcac if algo == "dcac" else []))
    seeds = [0, 1, 2]
    many = train_seeds(configs_for_seeds(base, seeds, lambda s: tmp_path / "many" / str(s)))
    for seed, summary in zip(seeds, many, strict=True):
        one = train({**base, "seed": seed, "run_dir": str(tmp_path / "one" / str(seed))})
        # the same environment and delay draws, the same transitions stored and updates
        for key in ("frames", "updates", "episodes", "replay", "late_states",
                    "skipped_states", "frozen_steps"):
            assert summary.get(key) == one.get(key), (seed, key)
        assert summary["process_seeds"] == seeds and "process_seeds" not in one
        returns = [r for e in summary["evaluations"] for r in e["returns"]]
        assert returns == pytest.approx([r for e in one["evaluations"] for r in e["returns"]],
                                        abs=1e-3)
        difference = _max_difference(_params(tmp_path / "many" / str(seed)),
                                     _params(tmp_path / "one" / str(seed)))
        assert difference < PARAM_TOLERANCE, seed
        # each seed's folder has a single-seed run's files; its config is seed k's own
        folder = tmp_path / "many" / str(seed)
        for name in ("config.json", "evaluations.json", "summary.json", "policy.pt",
                     "checkpoint.pt", "progress.json"):
            assert (folder / name).exists(), name
        saved = json.loads((folder / "config.json").read_text())
        assert saved["seed"] == seed and saved["seeds"] is None
    # the seeds are not copies of each other
    first, second = (_params(tmp_path / "many" / str(s)) for s in seeds[:2])
    assert _max_difference(first, second) > 1e-2
    assert many[0]["replay"] != many[1]["replay"] or many[0]["evaluations"] != many[1][
        "evaluations"]


def _kill_after_a_checkpoint(args: list[str], watched: Path) -> None:
    proc = subprocess.Popen([sys.executable, str(ROOT / "recipes" / "train.py"), *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    deadline = time.time() + 120
    while not watched.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"


def _run_dirs(root: Path) -> list[Path]:
    return sorted(root.glob("conservative_bpql/inverted_pendulum/*/seed*"))


def _recipe(args: list[str]) -> None:
    done = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_a_killed_k_seed_run_resumes_to_the_uninterrupted_k_seed_run_bitwise(tmp_path):
    args = [*TINY, "seeds=[0,1]", "algo=conservative_bpql", "env=inverted_pendulum"]
    _recipe([*args, f"runs_root={tmp_path / 'whole'}"])
    killed = tmp_path / "killed"
    # the last file a segment writes: both seeds have checkpointed (a kill between two
    # seeds' checkpoints is the next test's case)
    watched = killed / "conservative_bpql/inverted_pendulum/uniform0-5/seed1/progress.json"
    _kill_after_a_checkpoint([*args, f"runs_root={killed}"], watched)
    dirs = _run_dirs(killed)
    assert len(dirs) == 2 and not any((d / "summary.json").exists() for d in dirs)
    _recipe([*args, f"runs_root={killed}"])
    wholes = _run_dirs(tmp_path / "whole")
    assert [d.name for d in wholes] == [d.name for d in dirs] == ["seed0", "seed1"]
    for run_dir, whole_dir in zip(dirs, wholes, strict=True):
        summary = json.loads((run_dir / "summary.json").read_text())
        whole = json.loads((whole_dir / "summary.json").read_text())
        for key in ("frames", "updates", "replay", "late_states", "skipped_states",
                    "evaluations"):
            if key == "evaluations":
                summary[key] = [{k: v for k, v in e.items() if k != "wall_clock"}
                                for e in summary[key]]
                whole[key] = [{k: v for k, v in e.items() if k != "wall_clock"}
                              for e in whole[key]]
            assert summary[key] == whole[key], key
        a, b = _params(run_dir), _params(whole_dir)
        assert a.keys() == b.keys() and len(a) > 0
        for key in a:
            assert torch.equal(a[key], b[key]), (run_dir.name, key)


def test_seeds_found_at_different_frames_are_brought_level_and_stay_each_their_own_run(
        tmp_path):
    """A kill between two seeds' checkpoints leaves them at different frames; the one
    behind catches up alone. Then only floating-point rounding (a stack of another size
    sums in another order) separates the seeds from their single-seed runs."""
    base = _cfg("algo=conservative_bpql", "env=inverted_pendulum")
    dirs = {s: tmp_path / "many" / str(s) for s in (0, 1)}
    # seed 0 alone for one checkpoint (400 of 600 frames), then both together
    train({**base, "seed": 0, "run_dir": str(dirs[0]), "total_frames": 400})
    (dirs[0] / "summary.json").unlink()
    summaries = train_seeds(configs_for_seeds(base, [0, 1], dirs.__getitem__))
    for seed in (0, 1):
        one = train({**base, "seed": seed, "run_dir": str(tmp_path / "one" / str(seed))})
        assert summaries[seed]["frames"] == one["frames"] == 600
        assert summaries[seed]["replay"] == one["replay"]
        assert summaries[seed]["updates"] == one["updates"]
        assert _max_difference(_params(dirs[seed]), _params(tmp_path / "one" / str(seed))) \
            < PARAM_TOLERANCE


def test_a_finished_seed_is_skipped_and_its_summary_returned(tmp_path):
    base = _cfg("algo=sac", "env=pendulum", "total_frames=200")
    dirs = {s: tmp_path / str(s) for s in (0, 1)}
    first = train({**base, "seed": 0, "run_dir": str(dirs[0])})
    summaries = train_seeds(configs_for_seeds(base, [0, 1], dirs.__getitem__))
    assert summaries[0] == first
    assert summaries[1]["frames"] == 200 and summaries[1]["process_seeds"] == [0, 1]


@pytest.mark.parametrize("algo", ["random", "delayed_sac_conservative", "vdpo"])
def test_agents_that_are_not_stacked_are_refused_naming_the_algo(algo, tmp_path):
    base = _cfg(f"algo={algo}")
    with pytest.raises(ConfigError, match=f"algo '{algo}'.*separately"):
        train_seeds(configs_for_seeds(base, [0, 1], lambda s: tmp_path / str(s)))
    assert not any(tmp_path.iterdir())  # refused before any run folder was made


def test_configs_that_differ_beyond_the_seed_are_refused(tmp_path):
    cfgs = configs_for_seeds(_cfg("algo=sac", "env=pendulum"), [0, 1],
                             lambda s: tmp_path / str(s))
    cfgs[1]["lr"] = 0.1
    with pytest.raises(ConfigError, match=r"seeds: the configs differ in \['lr'\]"):
        train_seeds(cfgs)
    same_dir = configs_for_seeds(_cfg("algo=sac", "env=pendulum"), [0, 1],
                                 lambda s: tmp_path / "one")
    with pytest.raises(ConfigError, match="run_dir"):
        train_seeds(same_dir)


@pytest.mark.parametrize("seeds", ["[0,0]", "[]", "[-1,2]", "3", "[a]"])
def test_bad_seed_lists_are_refused_naming_the_key(seeds):
    try:
        cfg = _cfg(f"seeds={seeds}")
    except Exception as error:  # Hydra refuses "[a]"-like values itself
        assert "seeds" in str(error)
        return
    with pytest.raises(ConfigError, match="seeds: got"):
        validate(cfg)


def test_a_negative_seed_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match="seed: got -1"):
        validate(_cfg("seed=-1"))
