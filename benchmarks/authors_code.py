"""Runs the authors' BPQL code and stores its evaluation curves as an anchors file.

    python benchmarks/authors_code.py run --code DIR --env Hopper-v5 --seeds 1 2 3 4 5 \\
        --logs DIR [--frames 100000] [--delay 5]
    python benchmarks/authors_code.py store --env Hopper-v5 --logs DIR [DIR ...] \\
        --anchors benchmarks/results/learning/anchors/bpql_authors_hopper_delay5.json

``run`` starts their ``main.py`` (a checkout of github jangwonkim-cocel/BPQL at the commit
``results/learning/anchors/authors_code.json`` names; another commit only with
``--allow-other-commit``, and each run records its commit) once a seed, one after the other,
on its defaults at a constant observation delay ``--delay`` and no action delay, one thread,
with ``benchmarks/authors_shim`` (``gym`` as gymnasium) on ``PYTHONPATH``. Each run works in
a scratch folder ``<logs>/scratch/`` (their code appends to ``./log/``; the folder stays),
prints its log to ``<logs>/<env>_seed<S>.log`` and keeps a record beside it
(``<env>_seed<S>.json``: the command and its environment variables, their commit, the
versions, the start; at its end the exit status and wall clock). A seed that ended well
with the same frames, delay and commit is skipped (with others, refused: use another
``--logs``); a seed still training (a process of their ``main.py`` with its ``--env-name``
and ``--random-seed``) is skipped; their code cannot resume, so a stopped or failed seed's
log and record move to ``<logs>/stopped/`` and the seed starts again. Ctrl-C or SIGTERM
stop the run in progress and record it as stopped.

``store`` reads the logs of ``--env`` in each ``--logs`` folder and its ``stopped/`` (not
other subfolders), beside the runs the anchors file holds, and keeps per seed the run that
reached the most frames (the stored one where two reach as far); each log that is not kept
is named with why. A log is not stored where its first line names another task, delay or
seed than its file name and ``--delay``, where a line is unreadable or its evaluations do
not run 5000, 10000, ... in order (two runs in one log), where its run is still going or
exited with an error, or where its record cannot be read. A run stopped part way keeps
``frames_reached`` below ``frames_asked``: the report reads it only on the measures it
reached. ``--frames`` and ``--delay`` are what a log without a record was asked for; an
anchors file of another task or delay is refused.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shutil
import signal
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
#: their code evaluates every this many of its steps (its ``--eval-freq`` default)
EVALUATE_EVERY = 5000
NUMBER = r"(-?\d+(?:\.\d+)?(?:e[-+]?\d+)?)"
#: their log's first line and one evaluation line
HEADER = re.compile(r"^Environment: (\S+), Obs\. Delayed Steps: (\d+), Act\. Delayed Steps: "
                    r"(\d+), Random Seed: (-?\d+) *$")
EVALUATION = re.compile(rf"^Eval +\| +Total Steps (\d+) +\| +Episodes (\d+) +\| +Average "
                        rf"Reward {NUMBER} +\| +Max reward {NUMBER} +\| +Min reward {NUMBER}$")
#: a gymnasium task id as their ``--env-name`` takes it
TASK = re.compile(r"^[A-Za-z][A-Za-z0-9_]*-v\d+$")
VERSIONED = ("torch", "gymnasium", "mujoco", "numpy")


class LogError(ValueError):
    """A log or record that cannot be stored as it is; the message says why."""


def versions() -> dict[str, str]:
    return {**{name: metadata.version(name) for name in VERSIONED},
            "python": platform.python_version()}


def commit_of(code: Path) -> str | None:
    found = subprocess.run(["git", "-C", str(code), "rev-parse", "HEAD"], capture_output=True,
                           text=True)
    return found.stdout.strip() if found.returncode == 0 else None


def read_log(log: Path) -> tuple[dict[str, Any], list[dict[str, float]]]:
    """Their log's header (env, delay, action delay, seed) and its evaluations: frames
    (their step count), training episodes so far, and the mean, max and min return of the
    evaluation's 5 episodes. A last line without its line break is one being written and is
    left out; a :class:`LogError` where the header or an evaluation line cannot be read or
    the evaluations do not run ``EVALUATE_EVERY``, 2 ``EVALUATE_EVERY``, ... in order."""
    text = log.read_text(errors="replace")
    lines = text.split("\n")[:-1]  # the part after the last line break is not finished
    header = HEADER.match(lines[0]) if lines else None
    if header is None:
        raise LogError("its first line is not their code's header (Environment: ...)")
    found = []
    for number, line in enumerate(lines[1:], 2):
        if not line.startswith("Eval"):
            continue
        match = EVALUATION.match(line.rstrip())
        if match is None:
            raise LogError(f"line {number} is not an evaluation line: {line[:120]!r}")
        found.append({"frames": int(match[1]), "episodes": int(match[2]),
                      **{k: float(v) for k, v in zip(("mean", "max", "min"),
                                                     match.groups()[2:], strict=True)}})
    frames = [e["frames"] for e in found]
    if frames != [EVALUATE_EVERY * i for i in range(1, len(found) + 1)]:
        raise LogError(f"its evaluations' steps run {frames[:4]}...; allowed: "
                       f"{EVALUATE_EVERY}, {2 * EVALUATE_EVERY}, ... in order (one run a log)")
    return {"env": header[1], "delay": int(header[2]), "act_delay": int(header[3]),
            "seed": int(header[4])}, found


def training_process(env: str, seed: int, proc: Path = Path("/proc")) -> int | None:
    """The process of their ``main.py`` training ``env`` at ``seed`` on this machine, if any
    (from ``/proc``: any such process, whoever started it)."""
    for entry in proc.iterdir() if proc.is_dir() else []:
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:  # it ended while being read
            continue
        if any(arg.endswith("main.py") for arg in argv) and _value(argv, "--env-name") == env \
                and _value(argv, "--random-seed") == str(seed):
            return int(entry.name)
    return None


def _value(argv: list[str], flag: str) -> str | None:
    return argv[argv.index(flag) + 1] if flag in argv[:-1] else None


def write_json(path: Path, value: dict[str, Any]) -> None:
    """A record or anchors file as this tool writes it: indented JSON and a line break."""
    path.write_text(json.dumps(value, indent=1) + "\n")


def read_record(path: Path) -> dict[str, Any]:
    """A run's record ({} where there is none); a :class:`LogError` where it cannot be
    read."""
    if not path.exists():
        return {}
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise LogError(f"its record {path} cannot be read ({error})") from None
    if not isinstance(record, dict):
        raise LogError(f"its record {path} is not a JSON object")
    return record


def run_seed(code: Path, env: str, seed: int, logs: Path, frames: int, delay: int,
             commit: str | None) -> str:
    """One run of their code; returns what became of it (``done``, ``skipped``...)."""
    name = f"{env}_seed{seed}"
    log, record_path = logs / f"{name}.log", logs / f"{name}.json"
    process = training_process(env, seed)
    if process is not None:
        return f"skipped (training in process {process})"
    try:
        record = read_record(record_path)
    except LogError as error:
        return f"refused ({error}; allowed: a record this tool wrote, or another --logs)"
    if record.get("rc") == 0:
        asked = (record.get("frames_asked"), record.get("delay"), record.get("commit"))
        if asked == (frames, delay, commit):
            return "skipped (it ended before)"
        return (f"refused (it ended before with --frames {asked[0]} --delay {asked[1]} at "
                f"commit {asked[2]}; allowed: the same, or another --logs folder)")
    if log.exists() or record_path.exists():  # stopped or failed: kept for store
        stopped = f"{name}.{int(time.time())}"
        (logs / "stopped").mkdir(exist_ok=True)
        for path, suffix in ((log, ".log"), (record_path, ".json")):
            if path.exists():
                os.replace(path, logs / "stopped" / f"{stopped}{suffix}")
    scratch = logs / "scratch" / name
    shutil.rmtree(scratch, ignore_errors=True)
    (scratch / "log").mkdir(parents=True)
    command = [sys.executable, "-u", str(code / "main.py"), "--env-name", env,
               "--random-seed", str(seed), "--obs-delayed-steps", str(delay),
               "--act-delayed-steps", "0", "--max-step", str(frames)]
    variables = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(SHIM)}
    start = time.time()
    record = {"env": env, "seed": seed, "frames_asked": frames, "delay": delay,
              "command": command, "variables": variables, "commit": commit,
              "versions": versions(), "started": start,
              "date": datetime.date.today().isoformat()}
    with open(log, "w") as out:
        child = subprocess.Popen(command, cwd=scratch, stdout=out, stderr=subprocess.STDOUT,
                                 env={**os.environ, **variables})
        write_json(record_path, record | {"pid": child.pid})
        try:
            rc = child.wait()
        except KeyboardInterrupt:
            child.terminate()
            child.wait()
            record |= {"stopped": True, "wall_s": round(time.time() - start, 1)}
            write_json(record_path, record)
            raise
    record |= {"rc": rc, "wall_s": round(time.time() - start, 1)}
    write_json(record_path, record)
    return "done" if rc == 0 else f"failed (exit status {rc}; log: {log})"


def stored_run(log: Path, seed: int, env: str, delay: int, frames_asked: int
               ) -> dict[str, Any]:
    """A log as an anchors run; a :class:`LogError` where it cannot be stored."""
    header, found = read_log(log)
    said = (header["env"], header["delay"], header["act_delay"], header["seed"])
    if said != (env, delay, 0, seed):
        raise LogError(f"its header says {header['env']}, delay {header['delay']}, action "
                       f"delay {header['act_delay']}, seed {header['seed']}; expected {env}, "
                       f"delay {delay}, action delay 0, seed {seed}")
    record = read_record(log.with_suffix(".json"))  # a stopped run's record moved with it
    process = None if log.parent.name == "stopped" else training_process(env, seed)
    if process is not None:
        raise LogError(f"still training (process {process})")
    if record.get("rc") not in (None, 0):
        raise LogError(f"its run exited with status {record['rc']}")
    if not found:
        raise LogError("no evaluation in it")
    asked = record.get("frames_asked", frames_asked)
    if found[-1]["frames"] > asked:
        raise LogError(f"it reached {found[-1]['frames']} steps, beyond the {asked} asked")
    run = {"seed": seed, "measured": record.get("date") or datetime.date.fromtimestamp(
               log.stat().st_mtime).isoformat(),
           "frames_reached": found[-1]["frames"], "frames_asked": asked,
           "versions": record.get("versions", "not recorded"), "commit": record.get("commit"),
           "evaluations": found}
    if record.get("rc") == 0 and found[-1]["frames"] >= asked:
        run["wall_s"] = record["wall_s"]
    return run


def read_anchors(anchors: Path, env: str, delay: int, frames: int) -> dict[str, Any]:
    """The anchors file's contents (a new header where it does not exist); a
    :class:`LogError` where it cannot be read or holds another task or delay."""
    if not anchors.exists():
        return describe(env, frames, delay)
    try:
        held = json.loads(anchors.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise LogError(f"{anchors} cannot be read ({error})") from None
    if not isinstance(held, dict) or not isinstance(held.get("runs", []), list):
        raise LogError(f"{anchors} is not an anchors file (an object with a list of runs)")
    task = (held.get("env"), held.get("delay"))
    if task == (None, None):  # a file written before it named its task: its text does
        what = held.get("what", "")
        task = (env if f" on {env} " in what else None,
                delay if f"observation delay of {delay} " in what else None)
    if task != (env, delay):
        raise LogError(f"{anchors} holds {task[0] or 'another task'} at delay "
                       f"{task[1] if task[1] is not None else 'another'}; expected {env} at "
                       f"delay {delay}")
    return held | {"env": env, "delay": delay}


def store(env: str, folders: list[Path], anchors: Path, frames: int, delay: int) -> list[str]:
    """Merges the logs into ``anchors``; returns one line per log that is not kept."""
    held = read_anchors(anchors, env, delay, frames)
    candidates: dict[int, list[tuple[str, dict[str, Any]]]] = {}
    for run in held.get("runs", []):
        candidates.setdefault(int(run["seed"]), []).append((str(anchors), run))
    said = []
    name = re.compile(rf"^{re.escape(env)}_seed([1-9]\d*)(?:\.\d+)?\.log$")
    for folder in folders:
        for log in sorted([*folder.glob("*.log"), *(folder / "stopped").glob("*.log")]):
            match = name.match(log.name)
            if match is None:
                continue
            try:
                run = stored_run(log, int(match[1]), env, delay, frames)
            except LogError as error:
                said.append(f"{log}: not stored: {error}")
                continue
            candidates.setdefault(run["seed"], []).append((str(log), run))
    held["runs"] = []
    for seed, runs in sorted(candidates.items()):
        kept_from, kept = max(runs, key=lambda pair: pair[1]["frames_reached"])
        held["runs"].append(kept)
        said += [f"{where}: seed {seed} to {run['frames_reached']}, not kept: {kept_from} "
                 f"reached {kept['frames_reached']}" for where, run in runs
                 if run is not kept and where != str(anchors)]
    anchors.parent.mkdir(parents=True, exist_ok=True)
    write_json(anchors, held)
    return said


def describe(env: str, frames: int, delay: int) -> dict[str, Any]:
    """The header of a new anchors file: what its curves are and how they were made."""
    return {
        "what": f"Evaluation returns of the authors' BPQL code (github jangwonkim-cocel/BPQL, "
                "at the commit each run records, unmodified but for a module gym.py that "
                f"re-exports gymnasium) on {env} with a constant observation delay of {delay} "
                "and no action delay, its default hyperparameters, one thread "
                f"(OMP_NUM_THREADS=1), evaluated every {EVALUATE_EVERY} steps over 5 episodes "
                "by its own evaluate() (mean of the 5 episode returns; max and min as it "
                f"prints them). Their step count includes the {delay} extra steps their "
                "wrapper adds to each episode. A run whose frames_reached is below its "
                "frames_asked was stopped there and holds the evaluations it reached.",
        "command": f"python benchmarks/authors_code.py run --code <their checkout> --env {env}"
                   f" --seeds S --logs <folder> --frames {frames} --delay {delay}",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, one run a core",
        "env": env, "delay": delay}


def _stop(*_: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="action", metavar="{run,store}")
    run_parser = commands.add_parser("run", help="run their code, one seed after the other")
    run_parser.add_argument("--code", type=Path, required=True,
                            help="a checkout of their code (its main.py)")
    run_parser.add_argument("--seeds", type=int, nargs="+", required=True,
                            help="their --random-seed, integers >= 1")
    run_parser.add_argument("--allow-other-commit", action="store_true",
                            help="run a checkout at another commit (each run records it)")
    run_parser.add_argument("--logs", type=Path, required=True,
                            help="the folder the logs and records go to (made if missing)")
    store_parser = commands.add_parser("store", help="their logs into an anchors file")
    store_parser.add_argument("--anchors", type=Path, required=True,
                              help="the anchors file (JSON), made if missing")
    store_parser.add_argument("--logs", type=Path, nargs="+", required=True,
                              help="folders `run` wrote, read with their stopped/")
    for sub in (run_parser, store_parser):
        sub.add_argument("--env", required=True, help="a MuJoCo task's id, e.g. Hopper-v5")
        sub.add_argument("--frames", type=int, default=100_000,
                         help=f"their --max-step, a multiple of {EVALUATE_EVERY} "
                         "(default 100000)")
        sub.add_argument("--delay", type=int, default=5,
                         help="their --obs-delayed-steps, >= 1 (default 5)")
    args = parser.parse_args(argv)
    if args.action is None:
        parser.error("got no command; allowed: run, store")
    for flag, value in (("--delay", args.delay),
                        *(("--seeds", s) for s in getattr(args, "seeds", []))):
        if value < 1:  # their code draws a random seed for a seed <= 0
            parser.error(f"{flag}: got {value}; allowed: an integer >= 1")
    if args.frames < EVALUATE_EVERY or args.frames % EVALUATE_EVERY:
        parser.error(f"--frames: got {args.frames}; allowed: a multiple of {EVALUATE_EVERY} "
                     "(their code evaluates every 5000 steps)")
    if not TASK.match(args.env):
        parser.error(f"--env: got {args.env!r}; allowed: a gymnasium task id such as "
                     "Hopper-v5")
    if args.action == "store":
        return _store(parser, args)
    args.code = args.code.resolve()
    if not (args.code / "main.py").is_file():
        parser.error(f"--code: {args.code} has no main.py; allowed: a checkout of github "
                     "jangwonkim-cocel/BPQL")
    if args.logs.exists() and not args.logs.is_dir():
        parser.error(f"--logs: {args.logs} is a file; allowed: a folder (made if missing)")
    commit = commit_of(args.code)
    if commit != PINNED and not args.allow_other_commit:
        parser.error(f"--code: {args.code} is at {commit or 'no git commit'}; allowed: "
                     f"{PINNED[:8]} (or --allow-other-commit, which records its commit)")
    args.logs.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, _stop)
    failed = 0
    for seed in args.seeds:
        try:
            what = run_seed(args.code, args.env, seed, args.logs, args.frames, args.delay,
                            commit)
        except KeyboardInterrupt:
            print(f"error: interrupted: {args.env} seed {seed} stopped (its log is kept; "
                  "`run` starts it again, `store` keeps it as a stopped run)", file=sys.stderr)
            return 130
        failed |= not what.startswith(("done", "skipped"))
        print(f"{args.env} seed {seed}: {what}", flush=True)
    return int(failed)


def _store(parser: OneLineParser, args: Any) -> int:
    missing = [str(f) for f in args.logs if not f.is_dir()]
    if missing:
        parser.error(f"--logs: not a folder: {', '.join(missing)}; allowed: folders that "
                     "`run` wrote")
    if args.anchors.is_dir():
        parser.error(f"--anchors: {args.anchors} is a folder; allowed: a JSON file")
    try:
        said = store(args.env, args.logs, args.anchors, args.frames, args.delay)
    except LogError as error:
        parser.error(f"--anchors: {error}")
    for line in said:
        print(line)
    held = json.loads(args.anchors.read_text())["runs"]
    print(f"{args.anchors}: " + (", ".join(f"seed {r['seed']} to {r['frames_reached']}"
                                           for r in held) or "no runs"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
