"""A run never touches what is not the run's: a folder holding a user's files is refused, a
resume drops CSV rows from the run's own logs only, a refused multi-seed call writes into no
seed's folder, a failed write leaves no temporary file, and every user mistake at a command
line is one line with a non-zero exit."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.test_records import TINY, _cfg, _killed_copy, _recipe
from torchrl_delay.checks import ConfigError, WriteError
from torchrl_delay.learners.registry import import_plugin
from torchrl_delay.training import checkpoint as checkpoint_module
from torchrl_delay.training import train, train_seeds
from torchrl_delay.training.records import check_same_run
from torchrl_delay.training.run_folder import (
    FILES_NAME,
    RunFiles,
    check_run_folder,
    drop_csv_rows_after,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("folder") / "run"
    train(_cfg(f"run_dir={run_dir}"))
    return run_dir


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


# --- a run folder is the run's ---------------------------------------------------------------

@pytest.mark.parametrize("files", [
    {"notes.txt": "mine"},
    {"config.json": '{"learning_rate": 3}'},  # another program's config.json
    {"config.json": "not json", "data.csv": "a,b\n"},
])
def test_a_folder_holding_the_users_files_is_refused_and_left_as_it_was(tmp_path, files):
    folder = tmp_path / "mine"
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text)
    before = _tree(folder)
    with pytest.raises(ConfigError, match=rf"run_dir: {folder} holds files this library did "
                                          r"not write \(.*\) and .*choose another run_dir"):
        train(_cfg(f"run_dir={folder}"))
    assert _tree(folder) == before and sorted(p.name for p in folder.iterdir()) == sorted(files)
    out = _recipe(f"run_dir={folder}", *TINY)
    assert out.returncode == 2 and "holds files this library did not write" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert _tree(folder) == before


def test_a_new_an_empty_and_a_run_folder_are_accepted(tmp_path, finished):
    check_run_folder(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    check_run_folder(tmp_path / "empty")
    check_run_folder(finished)
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        check_run_folder(tmp_path / "a_file")


def test_a_run_records_every_file_it_wrote(finished):
    recorded = set(json.loads((finished / FILES_NAME).read_text())["files"])
    written = {str(p.relative_to(finished)) for p in finished.rglob("*") if p.is_file()}
    assert written - {"run.lock"} == recorded  # the lock is the folder's, emptied on exit
    assert {"config.json", "checkpoint.pt", "summary.json", "policy.pt",
            "logs/scalars/eval/return.csv"} <= recorded


def _with_rows_after_checkpoint(run_dir: Path, frames: int) -> dict[str, str]:
    """Appends to every CSV the run wrote a row past the checkpoint (as a kill after a log
    and before the next checkpoint leaves it); returns the files as they should end up."""
    expected = {}
    for path in RunFiles(run_dir).csv_files():
        expected[str(path)] = path.read_text()
        with open(path, "a") as handle:
            handle.write(f"{frames + 50},1.0\n")
    return expected


def test_a_resume_drops_rows_from_the_runs_csv_files_only(finished, tmp_path):
    run_dir = _killed_copy(finished, tmp_path)
    expected = _with_rows_after_checkpoint(run_dir, 100)
    assert expected
    mine = {"logs/mine.csv": "step,value\n1,2\n999,3\n",  # a header of its own
            "logs/scalars/mine.csv": "150,1.0\n", "notes.csv": "x\n"}
    for name, text in mine.items():
        (run_dir / name).write_text(text)
    drop_csv_rows_after(RunFiles(run_dir), 100)
    for path, text in expected.items():
        assert Path(path).read_text() == text
    for name, text in mine.items():
        assert (run_dir / name).read_text() == text


def test_a_run_folder_without_its_list_of_files_drops_rows_from_the_loops_logs(finished,
                                                                              tmp_path):
    run_dir = _killed_copy(finished, tmp_path)
    (run_dir / FILES_NAME).unlink()  # a run folder written before the list existed
    return_log = run_dir / "logs/scalars/eval/return.csv"
    kept = return_log.read_text()
    return_log.write_text(kept + "150,9.0\n")
    (run_dir / "logs/scalars/mine.csv").write_text("150,1.0\n")
    summary = train(_cfg(f"run_dir={run_dir}", "total_frames=150"))
    assert summary["frames"] == 150
    steps = [line.split(",")[0] for line in return_log.read_text().splitlines()]
    assert steps == ["50", "100", "150"] and "9.0" not in return_log.read_text()
    assert (run_dir / "logs/scalars/mine.csv").read_text() == "150,1.0\n"
    assert "logs/scalars/mine.csv" not in json.loads((run_dir / FILES_NAME).read_text())["files"]


# --- nothing recorded for what never trained ----------------------------------------------------

def test_a_refused_multi_seed_call_writes_into_no_seeds_folder(finished, tmp_path):
    root = tmp_path / "runs"
    seed1 = root / "seed1"
    shutil.copytree(finished, seed1)  # seed 1 finished, with lr 0.001
    before = _tree(seed1)
    cfgs = [_cfg(f"run_dir={root / f'seed{s}'}", f"seed={s}", "lr=0.002") for s in (0, 1)]
    for cfg in cfgs:
        cfg["seed"] = 1 if "seed1" in cfg["run_dir"] else 0
    hydra = [{".hydra/config.yaml": "lr: 0.002\n"}] * 2
    with pytest.raises(ConfigError, match=r"lr: 0.001 recorded, 0.002 asked"):
        train_seeds(cfgs, hydra)
    assert not (root / "seed0").exists()  # not even the folder its lock made
    assert _tree(seed1) == before


def test_a_shrinking_total_frames_is_named_as_what_it_is():
    recorded = {"total_frames": 900, "lr": 0.001}
    note = check_same_run(recorded, {"total_frames": 600, "lr": 0.001}, run_dir=Path("r"),
                          frames=500, finished=False)
    assert note == "r: total_frames 900 -> 600: the run is shortened; it has 500 frames and " \
                   "stops at 600"
    with pytest.raises(ConfigError, match="total_frames below the 500 frames it has trained"):
        check_same_run(recorded, {"total_frames": 400, "lr": 0.001}, run_dir=Path("r"),
                       frames=500, finished=False)


# --- configs that cannot learn are refused before anything starts ------------------------------

@pytest.mark.parametrize(("overrides", "message"), [
    (["delay.high=60", "checkpoint_every=50", "env.max_episode_steps=100"],
     r"delay: got 'uniform0-60 \(Δmax 60\)'; allowed: Δmax below checkpoint_every \(50\)"),
    (["update_after=1000"], r"update_after: got 1000; allowed: at most total_frames \(100\)"),
    (["batch_size=200", "buffer_size=1000"],
     r"batch_size: got 200; allowed: at most total_frames \(100\)"),
    (["utd_ratio=0"], r"utd_ratio: got 0; allowed: an integer >= 1 for a learning agent"),
])
def test_a_config_that_would_finish_without_an_update_is_refused(tmp_path, overrides, message):
    with pytest.raises(ConfigError, match=message):
        train(_cfg(f"run_dir={tmp_path / 'run'}", *overrides))
    assert not (tmp_path / "run").exists()


def test_the_random_agent_needs_no_update(tmp_path):
    summary = train(_cfg(f"run_dir={tmp_path / 'run'}", "algo=random", "delay=none",
                         "update_after=1000", "batch_size=200", "buffer_size=1000"))
    assert summary["finished"] and summary["updates"] == 0


# --- a failed write ------------------------------------------------------------------------------

class _FullDisk:
    """A file handle on a disk with ``room`` bytes left: then ENOSPC, as the kernel says."""

    def __init__(self, path, mode, room: int):
        self.handle, self.room = open(path, mode), room  # noqa: SIM115

    def write(self, data) -> int:
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.handle.write(data)

    def __getattr__(self, name):
        return getattr(self.handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.handle.close()


@pytest.mark.parametrize("room", [0, 100, 10_000])
def test_a_full_disk_names_the_file_and_leaves_no_temporary_file(tmp_path, monkeypatch, room):
    path = tmp_path / "checkpoint.pt"
    checkpoint_module.atomic_save({"old": 1}, path)
    monkeypatch.setattr(checkpoint_module, "open",
                        lambda p, mode: _FullDisk(p, mode, room), raising=False)
    with pytest.raises(WriteError, match=rf"cannot write {path} \(.*; .* free there\); the "
                                         r"previous file is kept"):
        checkpoint_module.atomic_save({"weights": torch.zeros(100_000)}, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]
    assert checkpoint_module.load(path) == {"old": 1}


def test_a_run_stopped_by_a_full_disk_resumes_once_there_is_room(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    real_open = open
    written = []

    def second_checkpoint_fails(p, mode):
        if Path(p).name == "checkpoint.pt.tmp":
            written.append(p)
            if len(written) == 2:
                return _FullDisk(p, mode, 0)
        return real_open(p, mode)

    monkeypatch.setattr(checkpoint_module, "open", second_checkpoint_fails, raising=False)
    with pytest.raises(WriteError, match=r"checkpoint\.pt"):
        train(_cfg(f"run_dir={run_dir}"))
    assert not (run_dir / "checkpoint.pt.tmp").exists()
    assert json.loads((run_dir / "progress.json").read_text())["frames"] == 50
    monkeypatch.undo()
    assert train(_cfg(f"run_dir={run_dir}"))["frames"] == 100


# --- one line for every user mistake at a command line --------------------------------------------

def _one_line(out: subprocess.CompletedProcess, message: str, code: int = 2) -> None:
    assert out.returncode == code, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], out.stderr


def test_ctrl_c_says_where_the_checkpoint_stands_and_the_same_command_resumes(tmp_path):
    run_dir = tmp_path / "run"
    args = [sys.executable, str(ROOT / "recipes" / "train.py"), f"run_dir={run_dir}", *TINY,
            "total_frames=100000", "eval_every=50000", "checkpoint_every=50"]
    # a shell's background job inherits SIGINT ignored; a terminal's Ctrl-C is not
    process = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, preexec_fn=lambda: signal.signal(signal.SIGINT,
                                                                           signal.SIG_DFL))
    deadline = time.monotonic() + 240
    while not (run_dir / "progress.json").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    out = subprocess.CompletedProcess(args, process.returncode, "", stderr)
    _one_line(out, "interrupted; the checkpoint holds ", code=130)
    assert "of 100000: run the same command to resume" in stderr
    saved = int(stderr.split("holds ")[1].split(" frames")[0])
    assert saved == json.loads((run_dir / "progress.json").read_text())["frames"] >= 50
    assert not list(run_dir.glob("*.tmp"))


@pytest.mark.parametrize(("source", "message"), [
    ("def f(:\n    pass\n", ", line 1: SyntaxError: invalid syntax"),
    ("x = 1\nraise RuntimeError('boom')\n", ", line 2 raised RuntimeError at import: boom"),
    ("from dataclasses import dataclass\nfrom typing import ClassVar\n"
     "from torchrl_delay.learners import AlgoConfig, register_learner\n\n\n"
     "@register_learner\n@dataclass\nclass Taken(AlgoConfig):\n"
     "    learner: str = 'dcac'\n",
     "raised ValueError at import: Taken.learner: 'dcac' is registered already"),
])
def test_a_broken_plugin_is_one_line_naming_its_file(tmp_path, source, message):
    plugin = tmp_path / "broken_agent.py"
    plugin.write_text(source)
    with pytest.raises(ConfigError, match=rf"algo.plugin: {plugin}.*{message}"):
        import_plugin(str(plugin))
    assert "torchrl_delay_plugin_broken_agent" not in sys.modules  # nothing half-imported


def test_a_broken_plugin_at_the_recipe_is_one_line(tmp_path):
    plugin = tmp_path / "agent.py"
    plugin.write_text("raise RuntimeError('boom')\n")
    out = _recipe(f"runs_root={tmp_path / 'runs'}", *TINY, f"+algo.plugin={plugin}")
    _one_line(out, f"algo.plugin: {plugin}, line 1 raised RuntimeError at import: boom")


def _sweep(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "learning" / "sweep.py"),
                           *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize(("content", "message"), [
    (None, "no such file"),
    ("- a\n", "got a list or nothing; allowed: a mapping with blocks"),
    ("blocks: [\n", "not readable as YAML"),
    ("", "blocks: got None; allowed: a non-empty list"),
    ("blocks:\n  - [no_such_experiment]\n", "Could not find 'experiment/no_such_experiment'"),
])
def test_a_bad_suite_file_is_one_line(tmp_path, content, message):
    suite = tmp_path / "suite.yaml"
    if content is not None:
        suite.write_text(content)
    _one_line(_sweep("--suite", str(suite), "--list"), message)


@pytest.mark.parametrize(("args", "message"), [
    (["lr=abc"], "lr=abc: Error merging override lr=abc; Value 'abc' of type 'str' could "
                 "not be converted to Float"),
    (["nosuchkey=1"], "Key 'nosuchkey' not in 'TrainConfig'"),
    (["--suite", "nosuite"], "--suite: got 'nosuite'; allowed: "),
])
def test_bad_sweep_overrides_are_one_line(args, message):
    suite = [] if "--suite" in args else ["--suite", "dcac_defaults"]
    _one_line(_sweep(*suite, "--list", *args), message)


def test_a_results_root_that_is_a_file_is_refused_before_anything_trains(tmp_path):
    blocker = tmp_path / "results"
    blocker.write_text("")
    _one_line(_sweep("--suite", "dcac_defaults", "--results-root", str(blocker)),
              f"--results-root: {blocker} is a file")


def test_evaluate_refuses_a_video_path_it_cannot_write_before_running(finished, tmp_path):
    out = _recipe(str(finished), "--episodes", "1", "--video", "/proc/no_video.mp4",
                  script="evaluate.py")
    _one_line(out, "video: cannot write /proc/no_video.mp4")
    folder = tmp_path / "a_folder.mp4"
    folder.mkdir()
    out = _recipe(str(finished), "--episodes", "1", "--video", str(folder),
                  script="evaluate.py")
    _one_line(out, f"video: {folder} is a folder")
    out = _recipe(str(finished), "--episodes", "1", "--video", str(tmp_path / "out.gif"),
                  script="evaluate.py")
    _one_line(out, "--video: got ")


@pytest.mark.parametrize(("args", "message"), [
    (["--env", "Foo-v0"], "env: got 'Foo-v0'; allowed: a registered gymnasium id"),
    (["--env", "InvertedPendulum-v5", "--seed", "-1"], "seed: got -1; allowed: an integer >= 0"),
    (["--env", "InvertedPendulum-v5", "--max-episode-steps", "0"], "max_episode_steps: got 0"),
])
def test_the_plant_refuses_bad_arguments_in_one_line_before_it_is_ready(args, message):
    out = subprocess.run([sys.executable, "-m", "torchrl_delay.network.plant",
                          "--to", "127.0.0.1:9", "--max-ticks", "5", *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    _one_line(out, message)
    assert "ready" not in out.stdout


@pytest.mark.parametrize(("args", "message"), [
    (["lr=abc"], "overrides: Error merging override lr=abc; Value 'abc' of type 'str' could "
                 "not be converted to Float"),
    (["algo=bpq"], "overrides: In 'train': Could not find 'algo/bpq'; allowed: bpql, "),
    (["lrr=1e-3"], "Key 'lrr' not in 'TrainConfig'"),
])
def test_a_hydra_composition_error_at_the_recipe_is_one_line(tmp_path, args, message):
    _one_line(_recipe(f"runs_root={tmp_path / 'runs'}", *args), message)
    assert not (tmp_path / "runs").exists()


def test_a_sweeps_later_job_is_refused_before_the_first_trains(tmp_path):
    root = tmp_path / "runs"
    out = _recipe("-m", "seed=0,-1", f"runs_root={root}", *TINY)
    _one_line(out, "seed=-1 ")
    assert "seed: got -1; allowed: an integer >= 0" in out.stderr and not root.exists()


def test_a_plugin_that_exits_at_import_is_one_line(tmp_path):
    plugin = tmp_path / "agent.py"
    plugin.write_text("import sys\nsys.exit(0)\n")
    with pytest.raises(ConfigError, match=r"called sys.exit\(0\) at import"):
        import_plugin(str(plugin))


@pytest.mark.parametrize(("script", "args", "message"), [
    ("plot.py", ["runs", "--out", "curves.xyz"], "--out: got 'curves.xyz'; allowed: a file "
                                                 "path ending in .png, .pdf, .svg"),
    ("theory_guidance.py", ["--gamma", "1"], "--gamma: got 1.0; allowed: a number in (0, 1)"),
    ("theory_guidance.py", ["--low", "6", "--max-delay", "3"], "--low: got 6; allowed: an "
                                                                "integer in 0..--max-delay (3)"),
    ("demo_timeline.py", ["--steps", "0"], "--steps: got 0; allowed: an integer >= 1"),
    ("network_demo.py", ["--episodes", "0"], "--episodes: got 0; allowed: an integer >= 1"),
    ("evaluate.py", ["some_run", "--video", "out.txt"], "--video: got 'out.txt'; allowed: a "
                                                        "file path ending in .mp4"),
    ("evaluate.py", ["some_run", "--episodes", "abc"], "argument --episodes: invalid int"),
])
def test_the_other_recipes_refuse_bad_arguments_in_one_line(tmp_path, script, args, message):
    out = subprocess.run([sys.executable, str(ROOT / "recipes" / script), *args],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    _one_line(out, message)
    assert sorted(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("args", "message"), [
    (["--host", "999.1.1.1"], "plant: cannot bind 999.1.1.1:0"),
    (["--to", "no.such.host.invalid:5600"], "--to: got no.such.host.invalid:5600, whose host "
                                            "does not resolve"),
])
def test_the_plant_refuses_an_address_it_cannot_use_in_one_line(args, message):
    base = ["--env", "InvertedPendulum-v5", "--max-ticks", "5"]
    to = [] if "--to" in args else ["--to", "127.0.0.1:9"]
    out = subprocess.run([sys.executable, "-m", "torchrl_delay.network.plant", *base, *to,
                          *args], capture_output=True, text=True, cwd=ROOT, timeout=120)
    _one_line(out, message)
