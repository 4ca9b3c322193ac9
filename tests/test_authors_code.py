"""benchmarks/authors_code.py: running the authors' BPQL code and storing its curves.

The authors' code itself is not run here (an hour a seed); a stand-in ``main.py`` prints
their log's lines and checks what the runner promises it: the ``gym`` shim, one thread, a
scratch folder to write ``./log/`` in.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "benchmarks" / "learning"))

import authors_code  # noqa: E402
import tidy  # noqa: E402

SCRIPT = ROOT / "benchmarks" / "authors_code.py"


def log_text(returns: list[float], every: int = 5000) -> str:
    """Their log: a header line, then one line an evaluation."""
    lines = ["Environment: Hopper-v5, Obs. Delayed Steps: 5, Act. Delayed Steps: 0, "
             "Random Seed: 1 ", ""]
    for i, value in enumerate(returns, 1):
        lines.append(f"Eval  |  Total Steps {i * every}  |  Episodes {10 * i}  |  Average "
                     f"Reward {value:.2f}  |  Max reward {value + 1:.2f}  |  Min reward "
                     f"{value - 1:.2f}")
    return "\n".join(lines) + "\n"


STAND_IN = textwrap.dedent("""
    import argparse, os, sys, time
    import gym  # the shim: gymnasium under the name gym
    assert gym.make is not None and gym.Wrapper is not None
    assert os.environ["OMP_NUM_THREADS"] == "1", os.environ.get("OMP_NUM_THREADS")
    parser = argparse.ArgumentParser()
    for flag in ("--env-name", "--random-seed", "--obs-delayed-steps", "--act-delayed-steps",
                 "--max-step"):
        parser.add_argument(flag)
    args = parser.parse_args()
    assert args.obs_delayed_steps == "5" and args.act_delayed_steps == "0"
    with open("./log/" + args.env_name + "_seed(" + args.random_seed + ").txt", "a") as f:
        f.write("written by the run\\n")
    if os.environ.get("STAND_IN_FAIL") == args.random_seed:
        sys.exit(3)
    for i in range(1, int(args.max_step) // 5000 + 1):
        print(f"Eval  |  Total Steps {i * 5000}  |  Episodes {i}  |  Average Reward "
              f"{100.0 * i + int(args.random_seed)}  |  Max reward 1.0  |  Min reward 0.0")
""")


def test_a_log_is_read_line_by_line():
    path = Path(__file__).parent / "data_authors.log"
    try:
        path.write_text(log_text([12.5, -3.25, 1e3]) + "Traceback: not an evaluation\n")
        found = authors_code.evaluations(path)
    finally:
        path.unlink()
    assert [e["frames"] for e in found] == [5000, 10000, 15000]
    assert [e["mean"] for e in found] == [12.5, -3.25, 1000.0]
    assert found[1] == {"frames": 10000, "episodes": 20, "mean": -3.25, "max": -2.25,
                        "min": -4.25}


def test_store_keeps_per_seed_the_run_that_reached_the_most_frames(tmp_path):
    logs = tmp_path / "logs"
    (logs / "stopped").mkdir(parents=True)
    anchors = tmp_path / "anchors.json"
    held = {"what": "their curves", "command": "theirs", "machine": "here", "runs": [
        {"seed": 2, "frames_reached": 30000, "frames_asked": 100000, "evaluations": [
            {"frames": f, "mean": 1.0} for f in range(5000, 30001, 5000)]},
        {"seed": 3, "frames_reached": 100000, "frames_asked": 100000, "evaluations": [
            {"frames": f, "mean": 7.0} for f in range(5000, 100001, 5000)]}]}
    anchors.write_text(json.dumps(held))
    # seed 1: stopped at 20k (with its record), then run again to the end
    (logs / "stopped" / "Hopper-v5_seed1.100.log").write_text(log_text([5.0] * 4))
    (logs / "stopped" / "Hopper-v5_seed1.100.json").write_text(json.dumps(
        {"frames_asked": 100000, "versions": {"torch": "x"}, "pid": 1, "date": "2026-01-01"}))
    (logs / "Hopper-v5_seed1.log").write_text(log_text([float(i) for i in range(20)]))
    (logs / "Hopper-v5_seed1.json").write_text(json.dumps(
        {"frames_asked": 100000, "versions": {"torch": "y"}, "pid": 1, "rc": 0,
         "wall_s": 3600.0, "date": "2026-01-02", "commit": authors_code.PINNED}))
    # seed 2: a log with no record, further than the stored 30k; seed 3: shorter than stored
    (logs / "Hopper-v5_seed2.log").write_text(log_text([2.0] * 9))
    (logs / "Hopper-v5_seed3.log").write_text(log_text([3.0] * 2))
    # another task's log and an empty log are not this task's runs
    (logs / "Walker2d-v5_seed1.log").write_text(log_text([9.0] * 20))
    (logs / "Hopper-v5_seed4.log").write_text("Environment: Hopper-v5\n")
    said = authors_code.store("Hopper-v5", [logs], anchors, 100000, 5)
    result = json.loads(anchors.read_text())
    assert {k: result[k] for k in ("what", "command", "machine")} == {
        "what": "their curves", "command": "theirs", "machine": "here"}
    runs = {r["seed"]: r for r in result["runs"]}
    assert sorted(runs) == [1, 2, 3]
    assert runs[1]["frames_reached"] == 100000 and runs[1]["wall_s"] == 3600.0
    assert runs[1]["versions"] == {"torch": "y"} and runs[1]["measured"] == "2026-01-02"
    assert runs[1]["commit"] == authors_code.PINNED
    assert runs[2]["frames_reached"] == 45000 and runs[2]["versions"] == "not recorded"
    assert "wall_s" not in runs[2]
    assert runs[3] == held["runs"][1]
    assert said == [f"{logs / 'Hopper-v5_seed4.log'}: no evaluation yet, not stored"]
    # the report reads the file: seed 2 stopped at 45k enters the early return only
    frame, _ = tidy.anchor_frames(result, "anchors.json", 100000)
    frame = frame.set_index("seed")
    assert frame.loc[2, "early"] == 2.0 and frame.loc[2, "final_window"] != \
        frame.loc[2, "final_window"]
    assert frame.loc[1, "final_window"] == pytest.approx(18.5)  # 95k and 100k: 18, 19


def test_store_leaves_out_a_run_still_going(tmp_path):
    (tmp_path / "Hopper-v5_seed1.log").write_text(log_text([1.0] * 3))
    (tmp_path / "Hopper-v5_seed1.json").write_text(json.dumps({"pid": __import__("os").getpid()}))
    anchors = tmp_path / "new.json"
    said = authors_code.store("Hopper-v5", [tmp_path], anchors, 100000, 5)
    assert said == [f"{tmp_path / 'Hopper-v5_seed1.log'}: still running (process "
                    f"{__import__('os').getpid()}), not stored"]
    written = json.loads(anchors.read_text())
    assert written["runs"] == [] and "Hopper-v5" in written["what"]


def stand_in_code(tmp_path: Path) -> Path:
    code = tmp_path / "their_code"
    code.mkdir()
    (code / "main.py").write_text(STAND_IN)
    return code


def run_script(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=120)


def test_run_refuses_code_off_the_pinned_commit_in_one_line(tmp_path):
    code = stand_in_code(tmp_path)
    found = run_script("run", "--code", str(code), "--env", "Hopper-v5", "--seeds", "1",
                       "--logs", str(tmp_path / "logs"))
    assert found.returncode == 2 and found.stdout == ""
    assert found.stderr == (f"error: --code: {code} is at no git commit; allowed: 5ae799ed "
                            "(or --allow-other-commit, which records its commit)\n")
    assert not (tmp_path / "logs").exists()


def test_run_runs_each_seed_once_in_a_scratch_folder_and_restarts_a_stopped_one(tmp_path):
    import os

    code, logs = stand_in_code(tmp_path), tmp_path / "logs"
    logs.mkdir()
    # seed 2 was stopped part way: its log and record (a process that is gone) stay
    (logs / "Hopper-v5_seed2.log").write_text(log_text([0.5]))
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (logs / "Hopper-v5_seed2.json").write_text(json.dumps({"pid": int(gone)}))
    args = ["run", "--code", str(code), "--env", "Hopper-v5", "--seeds", "1", "2", "3",
            "--logs", str(logs), "--frames", "20000", "--allow-other-commit"]
    found = run_script(*args, env={**os.environ, "STAND_IN_FAIL": "3"})
    assert found.returncode == 1, found.stderr
    lines = found.stdout.splitlines()
    assert lines[:2] == ["Hopper-v5 seed 1: done", "Hopper-v5 seed 2: done"]
    assert lines[2].startswith("Hopper-v5 seed 3: failed (exit status 3; log: ")
    record = json.loads((logs / "Hopper-v5_seed1.json").read_text())
    assert record["rc"] == 0 and record["commit"] is None and record["frames_asked"] == 20000
    assert set(record["versions"]) == {"torch", "gymnasium", "mujoco", "numpy", "python"}
    assert [e["mean"] for e in authors_code.evaluations(logs / "Hopper-v5_seed1.log")] == [
        101.0, 201.0, 301.0, 401.0]
    assert sorted(p.name for p in (logs / "stopped").iterdir())[0].startswith(
        "Hopper-v5_seed2.")
    assert len(list((logs / "stopped").iterdir())) == 2  # the stopped log and its record
    assert not (code / "log").exists()  # their ./log/ went to the scratch folder
    assert (logs / "scratch" / "Hopper-v5_seed1" / "log" / "Hopper-v5_seed(1).txt").exists()
    again = run_script(*args)
    assert again.stdout.splitlines() == ["Hopper-v5 seed 1: skipped (it ended before)",
                                         "Hopper-v5 seed 2: skipped (it ended before)",
                                         "Hopper-v5 seed 3: done"]
    stored = run_script("store", "--env", "Hopper-v5", "--logs", str(logs), "--anchors",
                        str(tmp_path / "a.json"), "--frames", "20000")
    assert stored.returncode == 0, stored.stderr
    assert stored.stdout.splitlines()[-1] == (f"{tmp_path / 'a.json'}: seed 1 to 20000, "
                                              "seed 2 to 20000, seed 3 to 20000")


@pytest.mark.parametrize("args, message", [
    (["run", "--code", ".", "--env", "Hopper-v5", "--seeds", "0", "--logs", "x"],
     "--seeds: got 0; allowed: an integer >= 1"),
    (["run", "--code", "docs", "--env", "Hopper-v5", "--seeds", "1", "--logs", "x"],
     "--code: docs has no main.py; allowed: a checkout of github jangwonkim-cocel/BPQL"),
    (["store", "--env", "Hopper-v5", "--logs", "README.md", "--anchors", "x.json"],
     "--logs: README.md is not a folder; allowed: folders that `run` wrote"),
    (["store", "--env", "Hopper-v5", "--logs", ".", "--anchors", "x.json", "--frames", "-5"],
     "--frames: got -5; allowed: an integer >= 1"),
])
def test_bad_input_is_one_line(args, message):
    found = run_script(*args)
    assert (found.returncode, found.stdout, found.stderr) == (2, "", f"error: {message}\n")
