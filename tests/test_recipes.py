"""The recipes run end to end and print what they promise (the README's main job included)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str) -> str:
    result = subprocess.run(
        [sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def test_demo_timeline_prints_the_timeline_and_the_proposition_check():
    out = run("recipes/demo_timeline.py", "--steps", "12", "--max-delay", "3")
    assert "conservative uses" in out and "normal uses" in out
    assert "bitwise identical" in out
    # the conservative agent uses s_{t-3} from t = 3 on: row t = 7 names s_4
    row = next(line for line in out.splitlines() if line.strip().startswith("7 "))
    assert "s_4" in row


def test_theory_guidance_prints_the_bounds_and_the_exact_gap():
    out = run("recipes/theory_guidance.py", "--max-delay", "3", "--states", "3")
    assert "Theorem 3.3" in out and "Theorem 3.4" in out and "not a valid bound" in out
    assert "J_meta =" in out and "gap =" in out


def test_the_readme_example_runs():
    readme = (ROOT / "README.md").read_text()
    blocks = [part.split("```", 1)[0] for part in readme.split("```python\n")[1:]]
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    rollout = namespace["rollout"]
    assert rollout["augmented_state"].shape == (100, 17 + 5 * 6)
    assert (rollout["observation"][:5] == 0).all() and (rollout["observation"][5:] != 0).any()


def test_the_slurm_path_composes_and_a_submitit_multirun_runs_up_to_the_scheduler(tmp_path):
    """What a cluster user meets, short of the scheduler: the ``slurm`` launcher config
    composes (submitit's SLURM launcher with the README's partition override), and the same
    multirun through submitit's local executor, which pickles each job and runs it in its own
    process as a SLURM node would, fills both run folders."""
    import json

    from hydra import compose, initialize_config_dir

    import torchrl_delay.training  # noqa: F401 - registers the config schemas it composes

    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=cpu"],
                      return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher") and launcher.partition == "cpu"
    assert launcher.cpus_per_task >= 1 and launcher.timeout_min > 0
    run("recipes/train.py", "-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10",
        f"runs_root={tmp_path}", "seed=0,1", "algo=sac", "delay=none", "total_frames=100",
        "frames_per_batch=50", "init_random_frames=50", "update_after=50", "batch_size=16",
        "hidden=[8]", "eval_every=100", "eval_episodes=1", "checkpoint_every=100",
        "env.max_episode_steps=40", "logger=none", "progress=false")
    for seed in (0, 1):
        summary = json.loads((tmp_path / "sac" / "inverted_pendulum" / "none" / f"seed{seed}"
                              / "summary.json").read_text())
        assert summary["finished"] and summary["seed"] == seed and summary["frames"] == 100
