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


def log_text(returns: list[float], seed: int = 1, env: str = "Hopper-v5", delay: int = 5,
             every: int = 5000) -> str:
    """Their log: a header line, then one line an evaluation."""
    lines = [f"Environment: {env}, Obs. Delayed Steps: {delay}, Act. Delayed Steps: 0, "
             f"Random Seed: {seed} ", ""]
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
    print(f"Environment: {args.env_name}, Obs. Delayed Steps: 5, Act. Delayed Steps: 0, "
          f"Random Seed: {args.random_seed} ")
    print()
    if os.environ.get("STAND_IN_SLEEP"):
        time.sleep(float(os.environ["STAND_IN_SLEEP"]))
    with open("./log/" + args.env_name + "_seed(" + args.random_seed + ").txt", "a") as f:
        f.write("written by the run\\n")
    if os.environ.get("STAND_IN_FAIL") == args.random_seed:
        sys.exit(3)
    for i in range(1, int(args.max_step) // 5000 + 1):
        print(f"Eval  |  Total Steps {i * 5000}  |  Episodes {i}  |  Average Reward "
              f"{100.0 * i + int(args.random_seed)}  |  Max reward 1.0  |  Min reward 0.0")
""")


def test_a_log_is_read_line_by_line(tmp_path):
    path = tmp_path / "Hopper-v5_seed3.log"
    path.write_text(log_text([12.5, -3.25, 1e3], seed=3) + "Traceback: not an evaluation\n")
    header, found = authors_code.read_log(path)
    assert header == {"env": "Hopper-v5", "delay": 5, "act_delay": 0, "seed": 3}
    assert [e["frames"] for e in found] == [5000, 10000, 15000]
    assert [e["mean"] for e in found] == [12.5, -3.25, 1000.0]
    assert found[1] == {"frames": 10000, "episodes": 20, "mean": -3.25, "max": -2.25,
                        "min": -4.25}
    # a last line still being written (no line break yet) is left out, not read short
    path.write_text(log_text([1.0, 2.0]) + "Eval  |  Total Steps 15000  |  Episodes 30  |  "
                    "Average Reward 3.00  |  Max reward 4.00  |  Min reward 13")
    assert [e["frames"] for e in authors_code.read_log(path)[1]] == [5000, 10000]


@pytest.mark.parametrize("text, message", [
    (log_text([1.0, 2.0]).replace("Reward 2.00", "Reward 2x0"),
     "line 4 is not an evaluation line: 'Eval  |  Total Steps 10000  |  Episodes 20  |  "
     "Average Reward 2x0  |  Max reward 3.00  |  Min reward 1.00'"),
    (log_text([1.0, 2.0]).replace("Reward 2.00", "Reward 2.0.0"), "line 4 is not an"),
    (log_text([1.0, 2.0, 3.0]) + log_text([5.0])[log_text([5.0]).index("Eval"):],
     "its evaluations' steps run [5000, 10000, 15000, 5000]...; allowed: 5000, 10000, ... "
     "in order (one run a log)"),
    ("Eval  |  Total Steps 5000\n", "its first line is not their code's header"),
    ("", "its first line is not their code's header"),
])
def test_a_log_that_cannot_be_read_as_it_is_says_why(tmp_path, text, message):
    path = tmp_path / "Hopper-v5_seed1.log"
    path.write_text(text)
    with pytest.raises(authors_code.LogError) as error:
        authors_code.read_log(path)
    assert str(error.value).startswith(message)


def test_store_keeps_per_seed_the_run_that_reached_the_most_frames(tmp_path):
    logs = tmp_path / "logs"
    (logs / "stopped").mkdir(parents=True)
    anchors = tmp_path / "anchors.json"
    what = "their curves on Hopper-v5 with a constant observation delay of 5 and so on"
    held = {"what": what, "command": "theirs", "machine": "here", "runs": [
        {"seed": 2, "frames_reached": 30000, "frames_asked": 100000, "evaluations": [
            {"frames": f, "mean": 1.0} for f in range(5000, 30001, 5000)]},
        {"seed": 3, "frames_reached": 100000, "frames_asked": 100000, "evaluations": [
            {"frames": f, "mean": 7.0} for f in range(5000, 100001, 5000)]}]}
    anchors.write_text(json.dumps(held))
    # seed 1: stopped at 20k (with its record), then run again to the end
    stopped = logs / "stopped" / "Hopper-v5_seed1.100.log"
    stopped.write_text(log_text([5.0] * 4))
    stopped.with_suffix(".json").write_text(json.dumps(
        {"frames_asked": 100000, "versions": {"torch": "x"}, "date": "2026-01-01"}))
    (logs / "Hopper-v5_seed1.log").write_text(log_text([float(i) for i in range(20)]))
    (logs / "Hopper-v5_seed1.json").write_text(json.dumps(
        {"frames_asked": 100000, "versions": {"torch": "y"}, "rc": 0,
         "wall_s": 3600.0, "date": "2026-01-02", "commit": authors_code.PINNED}))
    # seed 2: a log with no record, further than the stored 30k; seed 3: shorter than stored
    (logs / "Hopper-v5_seed2.log").write_text(log_text([2.0] * 9, seed=2))
    (logs / "Hopper-v5_seed3.log").write_text(log_text([3.0] * 2, seed=3))
    # not this task's runs, or not storable: each named, and nothing of them stored
    (logs / "Walker2d-v5_seed1.log").write_text(log_text([9.0] * 20, env="Walker2d-v5"))
    (logs / "Hopper-v5_seedX.log").write_text("anything")
    (logs / "Hopper-v5_seed4.log").write_text("Environment: Hopper-v5\n")
    (logs / "Hopper-v5_seed5.log").write_text(log_text([9.0] * 20, seed=9))
    (logs / "Hopper-v5_seed6.log").write_text(log_text([9.0] * 2, seed=6))
    (logs / "Hopper-v5_seed6.json").write_text(json.dumps({"rc": 1}))
    (logs / "Hopper-v5_seed7.log").write_text(log_text([9.0] * 2, seed=7))
    (logs / "Hopper-v5_seed7.json").write_text('{"rc": ')
    said = authors_code.store("Hopper-v5", [logs], anchors, 100000, 5)
    result = json.loads(anchors.read_text())
    assert {k: result[k] for k in ("what", "command", "machine", "env", "delay")} == {
        "what": what, "command": "theirs", "machine": "here", "env": "Hopper-v5", "delay": 5}
    runs = {r["seed"]: r for r in result["runs"]}
    assert sorted(runs) == [1, 2, 3]
    assert runs[1]["frames_reached"] == 100000 and runs[1]["wall_s"] == 3600.0
    assert runs[1]["versions"] == {"torch": "y"} and runs[1]["measured"] == "2026-01-02"
    assert runs[1]["commit"] == authors_code.PINNED
    assert runs[2]["frames_reached"] == 45000 and runs[2]["versions"] == "not recorded"
    assert "wall_s" not in runs[2]
    assert runs[3] == held["runs"][1]
    assert said[:3] == [
        f"{logs / 'Hopper-v5_seed4.log'}: not stored: its first line is not their code's "
        "header (Environment: ...)",
        f"{logs / 'Hopper-v5_seed5.log'}: not stored: its header says Hopper-v5, delay 5, "
        "action delay 0, seed 9; expected Hopper-v5, delay 5, action delay 0, seed 5",
        f"{logs / 'Hopper-v5_seed6.log'}: not stored: its run exited with status 1"]
    assert said[3].startswith(f"{logs / 'Hopper-v5_seed7.log'}: not stored: its record ")
    assert said[4:] == [
        f"{stopped}: seed 1 to 20000, not kept: {logs / 'Hopper-v5_seed1.log'} reached 100000",
        f"{logs / 'Hopper-v5_seed3.log'}: seed 3 to 10000, not kept: {anchors} reached 100000"]
    # the report reads the file: seed 2 stopped at 45k enters the early return only
    frame, _ = tidy.anchor_frames(result, "anchors.json", 100000)
    frame = frame.set_index("seed")
    assert frame.loc[2, "early"] == 2.0 and frame.loc[2, "final_window"] != \
        frame.loc[2, "final_window"]
    assert frame.loc[1, "final_window"] == pytest.approx(18.5)  # 95k and 100k: 18, 19
    # an anchors file of another task or delay is refused before anything is written
    for env, delay in (("Walker2d-v5", 5), ("Hopper-v5", 3)):
        with pytest.raises(authors_code.LogError, match="expected"):
            authors_code.store(env, [logs], anchors, 100000, delay)
    assert json.loads(anchors.read_text()) == result


def test_store_leaves_out_a_run_still_going(tmp_path):
    (tmp_path / "Hopper-v5_seed1.log").write_text(log_text([1.0] * 3))
    # a process of their main.py at this task and seed, whoever started it
    going = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "main.py",
                              "--env-name", "Hopper-v5", "--random-seed", "1"])
    try:
        anchors = tmp_path / "new.json"
        said = authors_code.store("Hopper-v5", [tmp_path], anchors, 100000, 5)
    finally:
        going.kill()
        going.wait()
    assert said == [f"{tmp_path / 'Hopper-v5_seed1.log'}: not stored: still training "
                    f"(process {going.pid})"]
    written = json.loads(anchors.read_text())
    assert written["runs"] == [] and "Hopper-v5" in written["what"]
    assert (written["env"], written["delay"]) == ("Hopper-v5", 5)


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
    # seed 2 was stopped part way: its log and record (no exit status) stay
    (logs / "Hopper-v5_seed2.log").write_text(log_text([0.5], seed=2))
    (logs / "Hopper-v5_seed2.json").write_text(json.dumps({"frames_asked": 20000}))
    args = ["run", "--code", str(code), "--env", "Hopper-v5", "--seeds", "1", "2", "3",
            "--logs", str(logs), "--frames", "20000", "--allow-other-commit"]
    found = run_script(*args, env={**os.environ, "STAND_IN_FAIL": "3"})
    assert found.returncode == 1, found.stderr
    lines = found.stdout.splitlines()
    assert lines[:2] == ["Hopper-v5 seed 1: done", "Hopper-v5 seed 2: done"]
    assert lines[2].startswith("Hopper-v5 seed 3: failed (exit status 3; log: ")
    record = json.loads((logs / "Hopper-v5_seed1.json").read_text())
    assert record["rc"] == 0 and record["commit"] is None and record["frames_asked"] == 20000
    assert record["variables"]["OMP_NUM_THREADS"] == "1"
    assert set(record["versions"]) == {"torch", "gymnasium", "mujoco", "numpy", "python"}
    assert [e["mean"] for e in authors_code.read_log(logs / "Hopper-v5_seed1.log")[1]] == [
        101.0, 201.0, 301.0, 401.0]
    stopped = sorted(p.name for p in (logs / "stopped").iterdir())
    assert [name.split(".")[0] for name in stopped] == ["Hopper-v5_seed2"] * 2  # log, record
    assert not (code / "log").exists()  # their ./log/ went to the scratch folder
    assert (logs / "scratch" / "Hopper-v5_seed1" / "log" / "Hopper-v5_seed(1).txt").exists()
    again = run_script(*args)  # the failed seed 3 starts again; the others are done
    assert again.stdout.splitlines() == ["Hopper-v5 seed 1: skipped (it ended before)",
                                         "Hopper-v5 seed 2: skipped (it ended before)",
                                         "Hopper-v5 seed 3: done"]
    other = run_script(*[a if a != "20000" else "40000" for a in args])
    assert other.returncode == 1
    assert other.stdout.splitlines()[0] == (
        "Hopper-v5 seed 1: refused (it ended before with --frames 20000 --delay 5 at commit "
        "None; allowed: the same, or another --logs folder)")
    stored = run_script("store", "--env", "Hopper-v5", "--logs", str(logs), "--anchors",
                        str(tmp_path / "a.json"), "--frames", "20000")
    assert stored.returncode == 0, stored.stderr
    out = stored.stdout.splitlines()
    assert out[-1] == (f"{tmp_path / 'a.json'}: seed 1 to 20000, seed 2 to 20000, "
                       "seed 3 to 20000")
    assert any(line.endswith("not stored: its run exited with status 3") for line in out)


def test_a_stopped_run_is_recorded_as_stopped_in_one_line(tmp_path):
    import os
    import signal
    import time

    code, logs = stand_in_code(tmp_path), tmp_path / "logs"
    tool = subprocess.Popen(
        [sys.executable, str(SCRIPT), "run", "--code", str(code), "--env", "Hopper-v5",
         "--seeds", "4", "--logs", str(logs), "--allow-other-commit"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "STAND_IN_SLEEP": "60"})
    record_path = logs / "Hopper-v5_seed4.json"
    for _ in range(200):
        if record_path.exists() and authors_code.training_process("Hopper-v5", 4):
            break
        time.sleep(0.1)
    child = authors_code.training_process("Hopper-v5", 4)
    assert child is not None
    tool.send_signal(signal.SIGTERM)
    out, err = tool.communicate(timeout=60)
    assert (tool.returncode, out) == (130, "")
    assert err == ("error: interrupted: Hopper-v5 seed 4 stopped (its log is kept; `run` "
                   "starts it again, `store` keeps it as a stopped run)\n")
    record = json.loads(record_path.read_text())
    assert record["stopped"] is True and "rc" not in record
    assert authors_code.training_process("Hopper-v5", 4) is None


@pytest.mark.parametrize("args, message", [
    (["run", "--code", ".", "--env", "Hopper-v5", "--seeds", "0", "--logs", "x"],
     "--seeds: got 0; allowed: an integer >= 1"),
    (["run", "--code", "docs", "--env", "Hopper-v5", "--seeds", "1", "--logs", "x"],
     f"--code: {ROOT / 'docs'} has no main.py; allowed: a checkout of github "
     "jangwonkim-cocel/BPQL"),
    (["run", "--code", "x", "--env", "../Hopper-v5", "--seeds", "1", "--logs", "x"],
     "--env: got '../Hopper-v5'; allowed: a gymnasium task id such as Hopper-v5"),
    (["store", "--env", "Hopper-v5", "--logs", "README.md", "--anchors", "x.json"],
     "--logs: not a folder: README.md; allowed: folders that `run` wrote"),
    (["store", "--env", "Hopper-v5", "--logs", ".", "--anchors", "docs"],
     "--anchors: docs is a folder; allowed: a JSON file"),
    (["store", "--env", "Hopper-v5", "--logs", ".", "--anchors", "README.md"],
     "--anchors: README.md cannot be read (Expecting value: line 1 column 1 (char 0))"),
    (["store", "--env", "Hopper-v5", "--logs", ".", "--anchors", "x.json", "--frames", "-5"],
     "--frames: got -5; allowed: a multiple of 5000 (their code evaluates every 5000 steps)"),
    (["store", "--env", "Hopper-v5", "--logs", ".", "--anchors", "x.json", "--frames",
      "12345"], "--frames: got 12345; allowed: a multiple of 5000"),
    ([], "got no command; allowed: run, store"),
])
def test_bad_input_is_one_line(args, message):
    found = run_script(*args)
    assert (found.returncode, found.stdout) == (2, "")
    assert found.stderr.startswith(f"error: {message}") and found.stderr.count("\n") == 1
