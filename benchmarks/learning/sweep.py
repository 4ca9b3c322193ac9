"""Runs the learning benchmark's Hydra multiruns as one queue, resumably.

``python benchmarks/learning/sweep.py [--suite cpu_scale] [--jobs 2] [--minutes M]``

The suite (``configs/benchmark/<suite>.yaml``) lists blocks of Hydra multirun experiments
(``configs/experiment/<name>.yaml``, each runnable alone with ``recipes/train.py -m``). This
script expands each experiment's ``hydra.sweeper.params`` the way Hydra's basic sweeper
does (the cartesian product, first key slowest), orders each block seed by seed and runs
the jobs ``--jobs`` at a time as ``recipes/train.py`` subprocesses, with no barrier between
experiments (Hydra's launcher waits for a whole multirun before the next one starts). A
block entry can also take part of a multirun (``{experiment: name, only: {seed: [0, 1]}}``)
to bring those cells forward; each job runs in the first block that lists it. The suite's
``together`` groups algos whose jobs start at once, one per core (Figure 5's pairs).

Resumable by construction: a job whose result file exists is skipped; a job whose run
folder has a checkpoint resumes from it (the train recipe's exact resume); a finished run
is exported to its result file as soon as it ends. Killing this script (or the machine)
loses at most each running job's steps since its last checkpoint. A job another process is
training (its run folder's lock is held) is skipped, so two queues never share a run. With
``--minutes``, a job is started only if its estimated duration (the frames it has left, at
the finished runs' measured speed) fits in what is left, so a session's last minutes go to
short jobs rather than to lost work.

With ``--seeds-per-process K`` (K > 1), the pending jobs of one experiment that differ only
in their seed run K at a time as one ``recipes/train.py seeds=[...]`` process (one stacked
update for all, :mod:`torchrl_delay.training.many_seeds`), each seed in its own run folder
exactly as its single-seed job. Each result file records the seeds its process held (the
summary's ``process_seeds``, the queue entry's ``process``). A stacked process is estimated at
its members' single-seed time, times K, over the speed-up measured for K seeds in
``benchmarks/results/train_throughput_seeds.json`` (1 where none is measured), until runs
stacked K at a time have finished here. Random-policy jobs and jobs of a ``together`` group
(timed side by side) always run alone.
"""

from __future__ import annotations

import argparse
import itertools
import json
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf
from store import REPO, RESULTS, export_run, finished_summary, load_results, result_path

from torchrl_delay.training.loop import PROGRESS_NAME
from torchrl_delay.training.run_lock import run_lock_holder

CONFIGS = REPO / "configs"
#: steps/s assumed before any run of the kind has finished (measured: 42 steps/s for
#: 256x256 SAC updates at one thread, benchmarks/results/train_throughput.md)
DEFAULT_RATE = {"learning": 35.0, "random": 1500.0}
#: aggregate steps/s of K seeds in one process against K processes on the same core
STACK_SPEEDUPS = REPO / "benchmarks" / "results" / "train_throughput_seeds.json"
#: each agent's update cost against BPQL's, side by side (benchmarks/update_cost.py)
UPDATE_COSTS = REPO / "benchmarks" / "results" / "update_cost.json"
#: losses whose update costs another order than the SAC family's: a kind of their own
OWN_KINDS = ("dcac", "vdpo")


def job_kind(loss: str) -> str:
    """``"random"``, ``"learning"`` (the SAC family) or a loss of :data:`OWN_KINDS`."""
    return "random" if loss == "none" else loss if loss in OWN_KINDS else "learning"


def update_cost_ratio(kind: str, path: Path = UPDATE_COSTS) -> float:
    """How many times a SAC-family update one update of ``kind`` costs, as measured; 1 for
    the SAC family, or where nothing is measured."""
    if kind in ("learning", "random") or not path.exists():
        return 1.0
    rows = [r for r in json.loads(path.read_text())["rows"] if r["loss"] == kind]
    return statistics.median(r["ratio_to_bpql"] for r in rows) if rows else 1.0


def single_rate(env_id: str, kind: str, rates: dict[tuple[str, str, int], float]) -> float:
    """Steps/s of one seed of ``kind`` on ``env_id``: measured where a run has finished, else
    the SAC family's measured (or assumed) rate over the measured update-cost ratio."""
    measured = rates.get((env_id, kind, 1))
    if measured is not None:
        return measured
    if kind == "random":
        return DEFAULT_RATE["random"]
    return rates.get((env_id, "learning", 1), DEFAULT_RATE["learning"]) / update_cost_ratio(kind)


@dataclass
class Job:
    experiment: str
    overrides: list[str]
    run_dir: Path
    runs_root: Path
    frames: int
    env_id: str
    kind: str  # "random", "learning" (the SAC family) or a loss of OWN_KINDS
    seed: int
    #: names of the jobs this one starts together with, one per core (the suite's ``together``)
    together: tuple[str, ...] = ()
    #: the networks' widths (for the stacked-process speed-up)
    hidden: tuple[int, ...] = ()
    #: the suite block that queued it: only a block's own seeds share a process
    block: int = 0

    @property
    def name(self) -> str:
        return " ".join(self.overrides)


def _compose(overrides: list[str], hydra_config: bool = False):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        return compose("train", overrides=overrides, return_hydra_config=hydra_config)


def expand(experiment: str) -> list[list[str]]:
    """The override lists of an experiment's multirun, in Hydra's basic-sweeper order."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    cfg = _compose([f"experiment={experiment}"], hydra_config=True)
    params = OmegaConf.to_container(cfg.hydra.sweeper.params) or {}
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    choices = [[f"{o.get_key_element()}={value}" for value in o.sweep_string_iterator()]
               if o.is_sweep_override()
               else [f"{o.get_key_element()}={o.get_value_element_as_str()}"]
               for o in parsed]
    return [[f"experiment={experiment}", *combo] for combo in itertools.product(*choices)]


def make_job(experiment: str, overrides: list[str]) -> Job:
    cfg = _compose(overrides)
    return Job(
        experiment=experiment, overrides=overrides, run_dir=REPO / cfg.run_dir,
        runs_root=REPO / cfg.runs_root, frames=int(cfg.total_frames), env_id=cfg.env.id,
        kind=job_kind(cfg.algo.loss), seed=int(cfg.seed),
        hidden=tuple(int(h) for h in cfg.hidden),
    )


class SuiteError(ValueError):
    """A suite file entry that cannot be expanded; the message names the entry."""


def _selected(experiment: str, only: dict, where: str) -> list[list[str]]:
    """The experiment's override lists whose values are among ``only``'s for every key."""
    allowed = {key: {str(v) for v in (values if isinstance(values, list) else [values])}
               for key, values in only.items()}
    combos = expand(experiment)
    keys = {item.split("=", 1)[0] for combo in combos for item in combo}
    unknown = sorted(set(allowed) - keys)
    if unknown:
        raise SuiteError(f"{where}: only: {', '.join(unknown)} is not swept or set by "
                         f"{experiment}; allowed: {', '.join(sorted(keys - {'experiment'}))}")
    chosen = [combo for combo in combos
              if all(dict(item.split("=", 1) for item in combo)[key] in values
                     for key, values in allowed.items())]
    if not chosen:
        raise SuiteError(f"{where}: only: {only} selects no job of {experiment}")
    return chosen


def _entry_overrides(entry, where: str) -> tuple[str, list[list[str]]]:
    """A block entry: an experiment's name, or ``{experiment: name, only: {key: values}}``."""
    if isinstance(entry, str):
        return entry, expand(entry)
    entry = OmegaConf.to_container(entry) if OmegaConf.is_config(entry) else entry
    if not isinstance(entry, dict) or "experiment" not in entry or set(entry) - {
            "experiment", "only"}:
        raise SuiteError(f"{where}: got {entry!r}; allowed: an experiment name, or a mapping "
                         "with 'experiment' and optionally 'only' ({key: value or [values]})")
    return entry["experiment"], _selected(entry["experiment"], entry.get("only") or {}, where)


def suite_jobs(suite: str) -> list[Job]:
    """Every job of ``configs/benchmark/<suite>.yaml``, in the order the queue runs them."""
    return load_suite(CONFIGS / "benchmark" / f"{suite}.yaml")


def load_suite(path: Path) -> list[Job]:
    """Every job of a suite file, block by block, seed by seed within a block.

    A block entry may select part of an experiment's multirun (``only``); a job listed by
    several blocks runs in the first, so an early block can bring some cells forward and a
    later one, naming the whole experiment, picks up the rest. ``together`` (optional) lists
    groups of algo names: jobs that differ only in an algo of one group are queued side by
    side, at the place of the group's last job, and started together (:func:`run`).
    """
    suite = OmegaConf.load(path)
    unknown = sorted(set(suite) - {"blocks", "together", "report"})
    if unknown:
        raise SuiteError(f"{path.name}: unknown key {', '.join(map(str, unknown))}; allowed: "
                         "blocks, together, report (what report.py reads)")
    jobs: list[Job] = []
    for index, block in enumerate(suite.blocks):
        block_jobs = []
        for entry in block:
            name, combos = _entry_overrides(entry, f"{path.name}, block {index}")
            for overrides in combos:
                block_jobs.append(make_job(name, overrides))
                block_jobs[-1].block = index
        jobs.extend(sorted(block_jobs, key=lambda job: job.seed))  # stable: file order kept
    unique = {job.run_dir: job for job in reversed(jobs)}  # first occurrence wins
    jobs = [job for job in jobs if unique[job.run_dir] is job]
    for group in _together_groups(suite.get("together"), path.name):
        jobs = _pair(jobs, group)
    return jobs


def _together_groups(groups, where: str) -> list[set[str]]:
    groups = [] if groups is None else OmegaConf.to_container(groups)
    if not isinstance(groups, list) or not all(
            isinstance(g, list) and len(g) >= 2 and all(isinstance(a, str) for a in g)
            for g in groups):
        raise SuiteError(f"{where}: together: got {groups!r}; allowed: a list of groups, each "
                         "a list of two or more algo names")
    return [set(group) for group in groups]


def _algo(job: Job) -> str | None:
    return next((o.split("=", 1)[1] for o in job.overrides if o.startswith("algo=")), None)


def _pair(jobs: list[Job], algos: set[str]) -> list[Job]:
    """Gives jobs that differ only in an algo of ``algos`` their partners' names, and queues
    each such set side by side where its last job was."""
    sets: dict[tuple[str, ...], list[Job]] = {}
    for job in jobs:
        if _algo(job) in algos:
            rest = tuple(o for o in job.overrides if not o.startswith("algo="))
            sets.setdefault(rest, []).append(job)
    groups = [members for members in sets.values() if len(members) >= 2]
    for members in groups:
        for job in members:
            job.together = tuple(other.name for other in members if other is not job)
    at_last = {members[-1].run_dir: members for members in groups}
    grouped = {job.run_dir for members in groups for job in members}
    ordered = []
    for job in jobs:
        if job.run_dir in at_last:
            ordered.extend(at_last[job.run_dir])
        elif job.run_dir not in grouped:
            ordered.append(job)
    return ordered


def measured_rates(results_root: Path) -> dict[tuple[str, str, int], float]:
    """Median steps/s of each seed of the finished runs, per (env id, kind, seeds in its
    process): a seed stacked K at a time counts its process's wall clock."""
    rates: dict[tuple[str, str, int], list[float]] = {}
    for record in load_results(results_root):
        summary = record["summary"]
        kind = job_kind(record["config"]["algo"]["loss"])
        stacked = len(summary.get("process_seeds") or [0])
        if summary["wall_clock_s"] > 0:
            rates.setdefault((summary["env"], kind, stacked), []).append(
                summary["frames"] / summary["wall_clock_s"])
    return {key: statistics.median(values) for key, values in rates.items()}


def stack_speedup(seeds: int, hidden: tuple[int, ...], path: Path = STACK_SPEEDUPS) -> float:
    """Measured aggregate speed-up of ``seeds`` seeds in one process on one thread over as
    many processes on that core (the nearest measured width and the largest measured seed
    count up to ``seeds``); 1 where nothing is measured."""
    if seeds == 1 or not path.exists():
        return 1.0
    rows = [row for row in json.loads(path.read_text())["rows"]
            if row["variant"] == "vectorized" and row["threads"] == 1
            and row["seeds"] <= seeds and "vs_separate" in row]
    if not rows:
        return 1.0
    width = hidden[0] if hidden else 256
    nearest = min(rows, key=lambda row: (abs(row["hidden"][0] - width), -row["seeds"]))
    return max(float(nearest["vs_separate"]), 1.0)


def frames_done(job: Job) -> int:
    """Frames a resumable job has behind it, from its last checkpoint's progress file."""
    path = job.run_dir / PROGRESS_NAME
    if not (path.exists() and (job.run_dir / "checkpoint.pt").exists()):
        return 0
    return int(json.loads(path.read_text())["frames"])


def estimate_s(job: Job, rates: dict[tuple[str, str, int], float], stacked: int = 1) -> float:
    """Seconds the job's frames still to run take at the measured rate, with margin, when it
    runs ``stacked`` seeds to a process (the measured per-seed rate of such processes, else
    the single-seed rate over :func:`stack_speedup`)."""
    rate = rates.get((job.env_id, job.kind, stacked))
    if rate is None:
        rate = single_rate(job.env_id, job.kind, rates) * stack_speedup(stacked, job.hidden) \
            / stacked
    left = max(job.frames - frames_done(job), 0)
    return 1.1 * left / rate + 30.0  # 10 % and half a minute of margin


def unit_estimate_s(unit: list[Job], rates: dict[tuple[str, str, int], float]) -> float:
    """Seconds one process of ``unit``'s jobs takes: its slowest seed's."""
    return max(estimate_s(job, rates, len(unit)) for job in unit)


def stack(jobs: list[Job], seeds_per_process: int) -> list[list[Job]]:
    """The jobs as processes: those of one suite block that differ only in their seed, up
    to ``seeds_per_process`` in one, at the place of the first; random-policy jobs and
    members of ``together`` groups alone."""
    units: list[list[Job]] = []
    open_units: dict[tuple, list[Job]] = {}
    for job in jobs:
        if seeds_per_process == 1 or job.kind != "learning" or job.together:
            units.append([job])
            continue
        key = (job.block, job.experiment,
               tuple(o for o in job.overrides if not o.startswith("seed=")))
        unit = open_units.get(key)
        if unit is None or len(unit) >= seeds_per_process:
            unit = open_units[key] = []
            units.append(unit)
        unit.append(job)
    return units


def _status(job: Job, results_root: Path) -> str:
    if result_path(results_root, job.runs_root, job.run_dir).exists():
        return "done"
    if run_lock_holder(job.run_dir) is not None:
        return "running"  # by another process: a second queue, a hand-started run
    if finished_summary(job.run_dir) is not None:
        return "finished"  # not exported yet
    if (job.run_dir / "checkpoint.pt").exists():
        return "resumable"
    return "new"


def _export(job: Job, results_root: Path, queue: dict | None = None) -> None:
    destination = result_path(results_root, job.runs_root, job.run_dir)
    export_run(job.run_dir, destination, job.experiment, queue)
    print(f"exported {destination}", flush=True)


def _command(unit: list[Job]) -> list[str]:
    """``recipes/train.py`` with the unit's overrides; several seeds as ``seeds=[...]``."""
    overrides = unit[0].overrides
    if len(unit) > 1:
        seeds = ",".join(str(job.seed) for job in unit)
        overrides = [*(o for o in overrides if not o.startswith("seed=")), f"seeds=[{seeds}]"]
    return [sys.executable, str(REPO / "recipes" / "train.py"), *overrides]


def _launch(unit: list[Job]) -> subprocess.Popen:
    """One process for the unit's jobs; its output goes to the first job's ``train.log``."""
    for job in unit:
        job.run_dir.mkdir(parents=True, exist_ok=True)
    log = open(unit[0].run_dir / "train.log", "a")  # noqa: SIM115 (closed with the process)
    process = subprocess.Popen(_command(unit), cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    process.log = log  # type: ignore[attr-defined]
    return process


def _unit_name(unit: list[Job]) -> str:
    if len(unit) == 1:
        return unit[0].name
    return f"{unit[0].name} (seeds {', '.join(str(job.seed) for job in unit)} in one process)"


def run(jobs: list[Job], results_root: Path, parallel: int, minutes: float | None,
        seeds_per_process: int = 1) -> int:
    """Runs the jobs not done yet, ``parallel`` processes at a time; returns 1 if any failed.

    SIGTERM (kill, a scheduler's stop) ends the queue like Ctrl-C: its running jobs are
    stopped with it rather than left running unattended beside the next queue's, and they
    resume from their checkpoints next time.

    A job with pending partners (``Job.together``) waits until nothing else runs and starts
    with them, and nothing new starts until the last of them ends, so each runs beside the
    others only, from first step to last (Figure 5's "same machine, same run"); meanwhile a
    free core idles rather than take a job that would run beside them. Each result file
    records the frames its run had when this queue launched it, the jobs that ran beside
    it in other processes (``beside``) and those in its own (``process``).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    deadline = None if minutes is None else time.monotonic() + 60.0 * minutes
    waiting: list[Job] = []
    elsewhere: list[Job] = []
    for job in jobs:
        status = _status(job, results_root)
        if status == "finished":
            _export(job, results_root)
        elif status == "running":
            elsewhere.append(job)
            print(f"skipped (another process is training it): {job.name}", flush=True)
        elif status != "done":
            waiting.append(job)
    pending = stack(waiting, seeds_per_process)
    done = len(jobs) - len(waiting) - len(elsewhere)
    print(f"{done} of {len(jobs)} jobs done; {len(waiting)} to run in {len(pending)} "
          "processes", flush=True)
    running: dict[subprocess.Popen, list[Job]] = {}
    beside: dict[str, set[str]] = {}
    started_at: dict[str, int] = {}
    alone: set[str] = set()  # running jobs launched as a group: nothing starts beside them
    failures = 0

    def running_jobs() -> list[Job]:
        return [job for unit in running.values() for job in unit]

    try:
        while pending or running:
            while pending and len(running) < parallel:
                if alone & {job.name for job in running_jobs()}:
                    break  # a group runs alone until its last member ends
                group = _next_group(pending, results_root, deadline, parallel)
                if group is None or (len(group) > 1 and running) or (
                        len(running) + len(group) > parallel):
                    break  # nothing fits, or a group waits until nothing else runs
                if len(group) > 1:
                    alone.update(unit[0].name for unit in group)
                for unit in group:
                    pending.remove(unit)
                    for job in unit:
                        started_at[job.name] = frames_done(job)
                        beside[job.name] = {other.name for other in running_jobs()}
                        for other in running_jobs():
                            beside[other.name].add(job.name)
                    running[_launch(unit)] = unit
                    print(f"started {_unit_name(unit)}", flush=True)
            if not running:
                print(f"{len(pending)} processes left: none fits in the time left", flush=True)
                break
            time.sleep(2.0)
            for process in [p for p in running if p.poll() is not None]:
                unit = running.pop(process)
                process.log.close()
                for job in unit:
                    if process.returncode == 0 and finished_summary(job.run_dir) is not None:
                        _export(job, results_root, {
                            "job": job.name, "started_at_frames": started_at[job.name],
                            "beside": sorted(beside[job.name]),
                            "process": [other.name for other in unit]})
                    else:
                        failures += 1
                        print(f"FAILED ({process.returncode}) {job.name}; log: "
                              f"{unit[0].run_dir / 'train.log'}", flush=True)
    finally:
        for process in running:  # they resume from their checkpoints next time
            process.terminate()
    return 1 if failures else 0


def _next_group(pending: list[list[Job]], results_root: Path, deadline: float | None,
                parallel: int) -> list[list[Job]] | None:
    """The next process (a unit of jobs) that fits in the time left, with its pending
    partners when there are cores enough for all, all fit and none has started (a resumed run
    cannot be timed side by side from its first step, so its group does not wait for it);
    None if nothing fits. Partners (``Job.together``) are always units of one job."""
    rates = measured_rates(results_root) if deadline is not None else {}
    left = None if deadline is None else deadline - time.monotonic()

    def fits(unit: list[Job]) -> bool:
        return left is None or unit_estimate_s(unit, rates) <= left

    unit = next((unit for unit in pending if fits(unit)), None)
    if unit is None:
        return None
    group = [unit, *[other for other in pending if other[0].name in unit[0].together]]
    fresh = all(frames_done(member[0]) == 0 for member in group)
    return group if len(group) <= parallel and fresh and all(map(fits, group)) else [unit]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="cpu_scale", help="configs/benchmark/<suite>.yaml")
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (one thread each)")
    parser.add_argument("--minutes", type=float, default=None,
                        help="start only jobs expected to finish within this many minutes")
    parser.add_argument("--results-root", type=Path, default=None,
                        help="where result files go (default benchmarks/results/learning/"
                        "<suite>); e.g. the main checkout's, when the sweep runs from a "
                        "git worktree pinned to one commit")
    parser.add_argument("--seeds-per-process", type=int, default=1,
                        help="run up to this many seeds of one cell as one process "
                        "(recipes/train.py seeds=[...]); 1: each seed alone")
    parser.add_argument("--list", action="store_true", help="list the jobs and their status")
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error(f"--jobs: got {args.jobs}; allowed: an integer >= 1")
    if args.seeds_per_process < 1:
        parser.error(f"--seeds-per-process: got {args.seeds_per_process}; allowed: an "
                     "integer >= 1")
    if args.minutes is not None and args.minutes <= 0:
        parser.error(f"--minutes: got {args.minutes}; allowed: a number > 0")
    suites = sorted(p.stem for p in (CONFIGS / "benchmark").glob("*.yaml"))
    if args.suite not in suites:
        parser.error(f"--suite: got {args.suite!r}; allowed: {', '.join(suites)} "
                     "(configs/benchmark/*.yaml)")
    results_root = args.results_root or RESULTS / args.suite
    try:
        jobs = suite_jobs(args.suite)
    except SuiteError as error:
        parser.error(str(error))
    if args.list:
        rates = measured_rates(results_root)
        waiting = [job for job in jobs if _status(job, results_root) in ("new", "resumable")]
        for unit in stack(waiting, args.seeds_per_process):
            print(f"process ~{unit_estimate_s(unit, rates) / 60:5.1f} min  {_unit_name(unit)}")
        for job in jobs:
            print(f"{_status(job, results_root):9s} ~{estimate_s(job, rates) / 60:5.1f} min  "
                  f"{job.name}")
        return 0
    return run(jobs, results_root, args.jobs, args.minutes, args.seeds_per_process)


if __name__ == "__main__":
    sys.exit(main())
