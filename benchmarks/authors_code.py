"""Runs the authors' BPQL code and stores its evaluation curves as an anchors file.

    python benchmarks/authors_code.py run --code DIR --env Hopper-v5 --seeds 1 2 3 4 5 \\
        --logs DIR [--frames 100000] [--delay 5]
    python benchmarks/authors_code.py store --env Hopper-v5 --logs DIR [DIR ...] \\
        --anchors benchmarks/results/learning/anchors/bpql_authors_hopper_delay5.json

``run`` starts their ``main.py`` (a checkout of github jangwonkim-cocel/BPQL at the commit
``results/learning/anchors/authors_code.json`` names; another commit only with
``--allow-other-commit``) once a seed, one after the other, on its defaults at a constant
observation delay ``--delay`` and no action delay, one thread, with
``benchmarks/authors_shim`` (``gym`` as gymnasium) on ``PYTHONPATH``. Each run works in a
scratch folder under ``--logs`` (their code appends to ``./log/``), prints its log to
``<logs>/<env>_seed<S>.log`` and keeps a record beside it (``<env>_seed<S>.json``: the
command, their commit, the versions, its process and start; at its end the exit status and
wall clock). A seed whose record says it ended well is skipped; their code cannot resume, so
a stopped seed's log moves to ``<logs>/stopped/`` and the seed starts again.

``store`` reads every log of ``--env`` under the ``--logs`` folders (their ``stopped/`` too)
beside the runs the anchors file holds, and keeps per seed the run that reached the most
frames (the stored one where two reach as far). A run whose process is still going is not
stored, and says so. A run stopped part way keeps ``frames_reached`` below
``frames_asked``: the report reads it only on the measures it reached.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from torchrl_delay.checks import OneLineParser

#: the authors' repository and the commit the anchors are of
AUTHORS_CODE = json.loads((Path(__file__).resolve().parent / "results" / "learning" / "anchors"
                           / "authors_code.json").read_text())
PINNED = AUTHORS_CODE["commit"]
SHIM = Path(__file__).resolve().parent / "authors_shim"
#: one evaluation line of their log
EVALUATION = re.compile(r"Eval +\| +Total Steps (\d+) +\| +Episodes (\d+) +\| +Average Reward "
                        r"([-\d.e+]+) +\| +Max reward ([-\d.e+]+) +\| +Min reward ([-\d.e+]+)")
VERSIONED = ("torch", "gymnasium", "mujoco", "numpy")


def versions() -> dict[str, str]:
    return {**{name: metadata.version(name) for name in VERSIONED},
            "python": platform.python_version()}


def commit_of(code: Path) -> str | None:
    found = subprocess.run(["git", "-C", str(code), "rev-parse", "HEAD"], capture_output=True,
                           text=True)
    return found.stdout.strip() if found.returncode == 0 else None


def evaluations(log: Path) -> list[dict[str, float]]:
    """The evaluations their log prints: frames (their step count), training episodes so
    far, and the mean, max and min return of the evaluation's 5 episodes."""
    found = []
    for line in log.read_text(errors="replace").splitlines():
        match = EVALUATION.search(line)
        if match:
            found.append({"frames": int(match[1]), "episodes": int(match[2]),
                          **{k: float(v) for k, v in zip(("mean", "max", "min"),
                                                         match.groups()[2:], strict=True)}})
    return found


def alive(record: dict[str, Any]) -> bool:
    """Whether the process a record names is still going (it has not recorded its end)."""
    if "rc" in record:
        return False
    try:
        os.kill(record["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_seed(code: Path, env: str, seed: int, logs: Path, frames: int, delay: int,
             commit: str | None) -> str:
    """One run of their code; returns what became of it (``done``, ``skipped``...)."""
    name = f"{env}_seed{seed}"
    log, record_path = logs / f"{name}.log", logs / f"{name}.json"
    if record_path.exists():
        record = json.loads(record_path.read_text())
        if record.get("rc") == 0:
            return "skipped (it ended before)"
        if alive(record):
            return f"skipped (running in process {record['pid']})"
    if log.exists():  # stopped part way: kept, with its record, for store; started again
        stopped = f"{name}.{int(log.stat().st_mtime)}"
        (logs / "stopped").mkdir(exist_ok=True)
        os.replace(log, logs / "stopped" / f"{stopped}.log")
        if record_path.exists():
            os.replace(record_path, logs / "stopped" / f"{stopped}.json")
    scratch = logs / "scratch" / name
    shutil.rmtree(scratch, ignore_errors=True)
    (scratch / "log").mkdir(parents=True)
    command = [sys.executable, "-u", str(code / "main.py"), "--env-name", env,
               "--random-seed", str(seed), "--obs-delayed-steps", str(delay),
               "--act-delayed-steps", "0", "--max-step", str(frames)]
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                   "PYTHONPATH": str(SHIM)}
    start = time.time()
    with open(log, "w") as out:
        child = subprocess.Popen(command, cwd=scratch, stdout=out, stderr=subprocess.STDOUT,
                                 env=environment)
        record = {"env": env, "seed": seed, "frames_asked": frames, "delay": delay,
                  "command": command[1:], "commit": commit, "versions": versions(),
                  "pid": child.pid, "started": start,
                  "date": datetime.date.today().isoformat()}
        record_path.write_text(json.dumps(record, indent=1) + "\n")
        rc = child.wait()
    record |= {"rc": rc, "wall_s": round(time.time() - start, 1)}
    record_path.write_text(json.dumps(record, indent=1) + "\n")
    return "done" if rc == 0 else f"failed (exit status {rc}; log: {log})"


def stored_run(log: Path, frames_asked: int) -> tuple[dict[str, Any] | None, str | None]:
    """A log as an anchors run, or None and why not."""
    found = evaluations(log)
    if not found:
        return None, f"{log}: no evaluation yet, not stored"
    seed = int(re.search(r"_seed(\d+)", log.name)[1])
    record_path = log.with_suffix(".json")  # a stopped run's record moved with its log
    record = json.loads(record_path.read_text()) if record_path.exists() else {}
    if record and alive(record) and log.parent.name != "stopped":
        return None, f"{log}: still running (process {record['pid']}), not stored"
    asked = record.get("frames_asked", frames_asked)
    run = {"seed": seed, "measured": record.get("date") or datetime.date.fromtimestamp(
               log.stat().st_mtime).isoformat(),
           "frames_reached": found[-1]["frames"], "frames_asked": asked,
           "versions": record.get("versions", "not recorded"), "commit": record.get("commit"),
           "evaluations": found}
    if record.get("rc") == 0 and found[-1]["frames"] >= asked:
        run["wall_s"] = record["wall_s"]
    return run, None


def store(env: str, folders: list[Path], anchors: Path, frames: int, delay: int) -> list[str]:
    """Merges the logs into ``anchors``; returns one line per log not stored."""
    held = json.loads(anchors.read_text()) if anchors.exists() else describe(env, frames, delay)
    candidates: dict[int, list[dict[str, Any]]] = {}
    for run in held.get("runs", []):
        candidates.setdefault(int(run["seed"]), []).append(run)
    said = []
    for folder in folders:
        for log in sorted([*folder.glob(f"{env}_seed*.log"),
                           *(folder / "stopped").glob(f"{env}_seed*.log")]):
            run, why = stored_run(log, frames)
            if run is None:
                said.append(why)
            else:
                candidates.setdefault(run["seed"], []).append(run)
    held["runs"] = [max(runs, key=lambda r: r["frames_reached"])
                    for _, runs in sorted(candidates.items())]
    anchors.parent.mkdir(parents=True, exist_ok=True)
    anchors.write_text(json.dumps(held, indent=1) + "\n")
    return said


def describe(env: str, frames: int, delay: int) -> dict[str, Any]:
    """The header of a new anchors file: what its curves are and how they were made."""
    return {
        "what": f"Evaluation returns of the authors' BPQL code (github jangwonkim-cocel/BPQL, "
                f"commit {PINNED[:8]}, unmodified but for a module gym.py that re-exports "
                f"gymnasium) on {env} with a constant observation delay of {delay} and no "
                "action delay, its default hyperparameters, one thread (OMP_NUM_THREADS=1), "
                "evaluated every 5000 steps over 5 episodes by its own evaluate() (mean of the "
                "5 episode returns; max and min as it prints them). Their step count includes "
                f"the {delay} extra steps their wrapper adds to each episode. A run whose "
                "frames_reached is below its frames_asked was stopped there and holds the "
                "evaluations it reached.",
        "command": f"python benchmarks/authors_code.py run --code <their checkout> --env {env}"
                   f" --seeds S --logs <folder> --frames {frames} --delay {delay}",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, one run at a time a core"}


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="action", required=True)
    run_parser = commands.add_parser("run", help="run their code, one seed after the other")
    run_parser.add_argument("--code", type=Path, required=True, help="their checkout")
    run_parser.add_argument("--seeds", type=int, nargs="+", required=True)
    run_parser.add_argument("--allow-other-commit", action="store_true")
    store_parser = commands.add_parser("store", help="their logs into an anchors file")
    store_parser.add_argument("--anchors", type=Path, required=True)
    for sub in (run_parser, store_parser):
        sub.add_argument("--env", required=True, help="a gymnasium MuJoCo task, e.g. Hopper-v5")
        sub.add_argument("--logs", type=Path, nargs="+" if sub is store_parser else None,
                         required=True, help="where the logs and records go")
        sub.add_argument("--frames", type=int, default=100_000, help="their --max-step")
        sub.add_argument("--delay", type=int, default=5, help="their --obs-delayed-steps")
    args = parser.parse_args(argv)
    for flag, value in (("--frames", args.frames), ("--delay", args.delay),
                        *(("--seeds", s) for s in getattr(args, "seeds", []))):
        if value < 1:  # their code draws a random seed for a seed <= 0
            parser.error(f"{flag}: got {value}; allowed: an integer >= 1")
    if args.action == "store":
        missing = [str(f) for f in args.logs if not f.is_dir()]
        if missing:
            parser.error(f"--logs: {', '.join(missing)} is not a folder; allowed: folders "
                         "that `run` wrote")
        for line in store(args.env, args.logs, args.anchors, args.frames, args.delay):
            print(line)
        held = json.loads(args.anchors.read_text())["runs"]
        print(f"{args.anchors}: " + ", ".join(f"seed {r['seed']} to {r['frames_reached']}"
                                               for r in held))
        return 0
    if not (args.code / "main.py").is_file():
        parser.error(f"--code: {args.code} has no main.py; allowed: a checkout of github "
                     "jangwonkim-cocel/BPQL")
    commit = commit_of(args.code)
    if commit != PINNED and not args.allow_other_commit:
        parser.error(f"--code: {args.code} is at {commit or 'no git commit'}; allowed: "
                     f"{PINNED[:8]} (or --allow-other-commit, which records its commit)")
    args.logs.mkdir(parents=True, exist_ok=True)
    failed = 0
    for seed in args.seeds:
        what = run_seed(args.code, args.env, seed, args.logs, args.frames, args.delay, commit)
        failed |= what.startswith("failed")
        print(f"{args.env} seed {seed}: {what}", flush=True)
    return int(failed)


if __name__ == "__main__":
    sys.exit(main())
