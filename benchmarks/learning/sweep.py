"""Runs a suite's Hydra multiruns one after the other, resumably.

``python benchmarks/learning/sweep.py [--suite cpu_scale] [--launcher local] [--jobs 2]
[--seeds-per-process K] [--list]``

Each entry of the suite file (``suites.py``) runs as Hydra multiruns, ``recipes/train.py -m
experiment=<name> hydra/launcher=<launcher>`` with the entry's runs that have work left as
sweep overrides (a run with a result file is never launched again, even where its run folder
is gone, as in a fresh clone; :func:`multiruns`): the launcher runs its jobs (``local``,
joblib: ``--jobs`` at once on this machine; ``slurm``, submitit: an array job on a cluster).
The train recipe resumes a killed run from its checkpoint, so running the sweep again
resumes it: the processes of runs stopped part way go first, each entry's in a multirun of
its own, then the entries in the suite's order (a machine that stops again loses least, and
no run waits part done while others start); an entry whose runs have all finished is not
launched. After each multirun every
finished run of the suite becomes its result file (``store.export_run``), with what the
sweep knows of it (``queue``: the frames it had at launch, the jobs of its multirun beside it
when they all ran at once and no other training process was seen on the machine meanwhile,
None where not known); while a multirun runs, its runs are exported as they finish.
``--seeds-per-process K`` (default: the suite file's ``seeds_per_process``, else 1) runs an
entry's seeds K to a process (``seeds=[...]``, one stacked update, each seed in its own run
folder) where the agent's config names a seed stack (the SAC family, DC/AC); VDPO,
delayed-SAC and random-policy entries run one seed a process. ``--list`` prints each job's
status and the time the rest of the suite should take at the finished runs' speed.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from store import REPO, RESULTS, export_run, finished_summary, result_path
from suites import (
    CONFIGS,
    Job,
    SuiteError,
    entry_label,
    estimate_s,
    frames_done,
    load_suite,
    measured_rates,
    processes,
    searchpath_overrides,
    stacks,
    suite_path,
    suite_seeds_per_process,
)

from torchrl_delay.checks import OneLineParser
from torchrl_delay.training.run_lock import run_lock_holder

#: how often a running multirun's finished runs become result files, each with its queue
#: record (a multirun of many processes may run for days; its runs finish in turns)
EXPORT_EVERY_S = 60.0
LAUNCHERS = sorted(p.stem for p in (CONFIGS / "hydra" / "launcher").glob("*.yaml"))


def status(job: Job, results_root: Path) -> str:
    """``done`` (exported), ``finished`` (not exported yet), ``running`` (another process
    holds its lock), ``resumable`` (a checkpoint) or ``new``."""
    if result_path(results_root, job.runs_root, job.run_dir).exists():
        return "done"
    if finished_summary(job.run_dir) is not None:
        return "finished"
    if run_lock_holder(job.run_dir) is not None:
        return "running"
    return "resumable" if (job.run_dir / "checkpoint.pt").exists() else "new"


def process_values(unit: list[Job], stacked: bool) -> dict[str, str]:
    """One process's sweep overrides as key -> value (``experiment`` left out); where the
    entry stacks seeds, its seeds as one ``seeds`` list in place of ``seed``."""
    values = dict(o.split("=", 1) for o in unit[0].overrides[1:])
    if stacked:
        del values["seed"]
        values["seeds"] = "[" + ",".join(str(job.seed) for job in unit) + "]"
    return values


def multiruns(units: list[list[Job]], stacked: bool) -> list[list[list[Job]]]:
    """The processes as Hydra multiruns, each exactly the cartesian product of its keys'
    values (a basic-sweeper multirun launches nothing else), in the processes' order.

    Two groups that differ in one key's values alone are merged (their union is again a
    product) until none do; a full grid becomes one multirun. Only processes with work left
    are passed in: a fresh checkout has the result files of finished runs but not their run
    folders, and the train recipe would train such a run again."""
    groups = [({key: [value] for key, value in process_values(unit, stacked).items()},
               [unit]) for unit in units]
    merged = True
    while merged:
        merged = False
        for i, j in itertools.combinations(range(len(groups)), 2):
            (a, units_a), (b, units_b) = groups[i], groups[j]
            differ = [key for key in a if set(a[key]) != set(b[key])]
            if len(differ) == 1:
                a[differ[0]] += b[differ[0]]
                units_a += units_b
                del groups[j]
                merged = True
                break
    return [sorted(group, key=units.index) for _, group in groups]


def command(name: str, units: list[list[Job]], stacked: bool, launcher: str, parallel: int,
            extra: list[str] = ()) -> list[str]:
    """The command line of the multirun that runs ``units`` (one group of
    :func:`multiruns`): every swept key set to its values, seeds as lists where stacked."""
    args = [sys.executable, str(REPO / "recipes" / "train.py"), "-m", f"experiment={name}",
            f"hydra/launcher={launcher}", *extra]
    if launcher == "local":
        args.append(f"hydra.launcher.n_jobs={parallel}")
    values: dict[str, list[str]] = {}
    for unit in units:
        for key, value in process_values(unit, stacked).items():
            if value not in values.setdefault(key, []):
                values[key].append(value)
    if stacked:
        args.append("~hydra.sweeper.params.seed")
    return args + [f"{key}={','.join(chosen)}" for key, chosen in values.items()]


def export_finished(jobs: list[Job], results_root: Path, queue: dict[str, dict]) -> None:
    for job in jobs:
        if status(job, results_root) == "finished":
            destination = result_path(results_root, job.runs_root, job.run_dir)
            export_run(job.run_dir, destination, job.experiment, queue.get(job.name))
            print(f"exported {destination}", flush=True)


def other_trainers(own_group: int | None, proc: Path = Path("/proc")) -> bool:
    """Whether a training process (an argument ending in ``train.py``) outside process group
    ``own_group`` (a multirun's, :func:`run_multirun`) runs on this machine: a hand-started
    run, another sweep's or an orphaned multirun. True where it cannot be told (no ``proc``
    folder, as off Linux)."""
    if not proc.is_dir():
        return True
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            stat = (entry / "stat").read_text()
        except OSError:  # it ended while being read
            continue
        if any(arg.endswith(b"train.py") for arg in argv):
            group = int(stat.rsplit(")", 1)[1].split()[2])  # after state and ppid
            if group != own_group:
                return True
    return False


def watch_neighbours(queue: dict[str, dict], own_group: int | None = None,
                     proc: Path = Path("/proc")) -> None:
    """Sets every ``beside`` of ``queue`` to None (not known) once a training process outside
    the multirun's process group ``own_group`` is seen (:func:`other_trainers`): its jobs no
    longer ran beside their own multirun's alone."""
    if any(entry["beside"] is not None for entry in queue.values()) and other_trainers(
            own_group, proc):
        for entry in queue.values():
            entry["beside"] = None


def run_multirun(args: list[str], log: Path,
                 while_running: Callable[[int], None] = lambda group: None) -> int:
    """One multirun as a child process group, reaped on every exit: Ctrl-C or SIGTERM stop
    its jobs too (they resume from their checkpoints next time). ``while_running`` is called
    with the group's id every :data:`EXPORT_EVERY_S` seconds until it ends."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as out:
        child = subprocess.Popen(args, cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        try:
            while True:
                try:
                    return child.wait(timeout=EXPORT_EVERY_S)
                except subprocess.TimeoutExpired:
                    while_running(child.pid)  # it leads a process group: its pid is the group's
        finally:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGTERM)
                try:
                    child.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    os.killpg(child.pid, signal.SIGKILL)
                    child.wait()


def sweep(suite: str | Path, results_root: Path, launcher: str = "local", parallel: int = 2,
          seeds_per_process: int = 1, extra: list[str] = ()) -> int:
    """Runs every entry with jobs left; returns 1 if a multirun failed."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    failed = 0
    entries = load_suite(suite_path(suite), extra)
    extra = [*searchpath_overrides(suite_path(suite)), *extra]
    # first the processes of runs stopped part way (a checkpoint), then the suite's order
    for resuming, (name, _, jobs) in itertools.product((True, False), entries):
        export_finished(jobs, results_root, {})
        left = [job for job in jobs if status(job, results_root) in ("new", "resumable")]
        units = [unit for unit in processes(left, seeds_per_process) if not resuming
                 or any(status(job, results_root) == "resumable" for job in unit)]
        if not units:
            continue
        stacked = stacks(left, seeds_per_process)
        log = jobs[0].runs_root / f"sweep-{name}.log"
        for group in multiruns(units, stacked):
            group_jobs = [job for unit in group for job in unit]
            together = len(group) <= parallel and launcher == "local"
            queue = {job.name: {"job": job.name, "started_at_frames": frames_done(job),
                                "beside": sorted(o.name for o in group_jobs if o is not job)
                                if together else None,
                                "process": [o.name for o in unit]}
                     for unit in group for job in unit}
            watch_neighbours(queue)  # before launch: any training process is another's
            args = command(name, group, stacked, launcher, parallel, extra)
            print(f"running {' '.join(args[2:])} ({len(group_jobs)} of the {len(left)} "
                  f"runs left of {len(jobs)})", flush=True)

            def export_watched(group: int | None = None, group_jobs=group_jobs,
                               queue=queue) -> None:
                watch_neighbours(queue, group)  # None once it ended: its processes are gone
                export_finished(group_jobs, results_root, queue)

            code = run_multirun(args, log, export_watched)
            export_watched()
            if code != 0:
                failed = 1
                print(f"FAILED ({code}): {' '.join(args[2:])}; log: {log}", flush=True)
    return failed


def list_jobs(suite: str | Path, results_root: Path, parallel: int, seeds_per_process: int,
              extra: list[str] = ()) -> None:
    rates = measured_rates(results_root)
    wall = 0.0
    for name, only, jobs in load_suite(suite_path(suite), extra):
        states = {job.name: status(job, results_root) for job in jobs}
        left = [job for job in jobs if states[job.name] in ("new", "resumable")]
        units = [estimate_s(unit, rates) for unit in processes(left, seeds_per_process)]
        # the entry's processes, `parallel` at once: no sooner than its longest one
        wall += max(sum(units) / parallel, max(units, default=0.0))
        done = sum(state in ("done", "finished") for state in states.values())
        running = sum(state == "running" for state in states.values())
        print(f"{entry_label(name, only)}: {done} of {len(jobs)} done"
              f"{f', {running} training in another process' if running else ''}; "
              f"~{sum(units) / 3600:.1f} process-hours left in {len(units)} "
              f"process{'es' if len(units) != 1 else ''}")
        for job in jobs:
            print(f"  {states[job.name]:9s} {job.name}")
    print(f"about {wall / 3600:.1f} h left at up to {parallel} "
          f"process{'es' if parallel != 1 else ''} at once")


def main() -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="cpu_scale",
                        help="configs/benchmark/<suite>.yaml, or a suite file's path")
    parser.add_argument("--launcher", default="local", help="configs/hydra/launcher/<name>")
    parser.add_argument("--jobs", type=int, default=2, help="processes at once (local)")
    parser.add_argument("--seeds-per-process", type=int, default=None,
                        help="seeds of one cell per process (seeds=[...]); 1: each alone "
                        "(default: the suite file's seeds_per_process, else 1)")
    parser.add_argument("--results-root", type=Path, default=None,
                        help="where result files go (default benchmarks/results/learning/"
                        "<suite>); e.g. the main checkout's, from a git worktree")
    parser.add_argument("--list", action="store_true", help="list the jobs and their status")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="Hydra overrides for every job (e.g. hydra.launcher.partition=cpu)")
    args = parser.parse_args()
    if args.launcher not in LAUNCHERS:
        parser.error(f"--launcher: got {args.launcher!r}; allowed: {', '.join(LAUNCHERS)}")
    for flag, value in (("--jobs", args.jobs), ("--seeds-per-process", args.seeds_per_process)):
        if value is not None and value < 1:
            parser.error(f"{flag}: got {value}; allowed: an integer >= 1")
    if args.results_root is not None and args.results_root.exists() \
            and not args.results_root.is_dir():
        return _one_line(f"--results-root: {args.results_root} is a file; allowed: a folder "
                         "(made if missing)")
    try:
        results_root = args.results_root or RESULTS / suite_path(args.suite).stem
        if args.seeds_per_process is None:
            args.seeds_per_process = suite_seeds_per_process(suite_path(args.suite))
        if args.list:
            list_jobs(args.suite, results_root, args.jobs, args.seeds_per_process,
                      args.overrides)
            return 0
        return sweep(args.suite, results_root, args.launcher, args.jobs,
                     args.seeds_per_process, args.overrides)
    except SuiteError as error:
        where = "overrides" if str(error).startswith("overrides ") else "--suite"
        return _one_line(f"{where}: {error}".replace("overrides: overrides ", "overrides: "))


def _one_line(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
