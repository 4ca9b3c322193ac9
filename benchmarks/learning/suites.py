"""A suite file (``configs/benchmark/<suite>.yaml``) read as jobs, and what each job costs.

A suite lists ``blocks`` of Hydra multirun experiments (``configs/experiment/<name>.yaml``);
an entry may take part of a multirun (``{experiment: name, only: {key: [values]}}``), and a
job listed twice belongs to its first block. Its ``report`` section says what
``report.py`` makes of the finished runs. A job's cost is its frames over the speed the
finished runs of its kind measured (``store.load_results``).
"""

from __future__ import annotations

import itertools
import json
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf
from store import REPO, agent_name, load_results, run_rate

from torchrl_delay.checks import ConfigError, first_lines

CONFIGS = REPO / "configs"
#: steps/s assumed for a kind before any of its runs has finished
DEFAULT_RATE = {"learning": 35.0, "random": 1500.0}
#: each agent's update cost against BPQL's, side by side (benchmarks/update_cost.py)
UPDATE_COSTS = REPO / "benchmarks" / "results" / "update_cost.json"
#: losses whose update costs another order than the SAC family's: a kind of their own
OWN_KINDS = ("dcac", "vdpo")

__all__ = ["Job", "SuiteError", "estimate_s", "expand", "frames_done", "job_kind",
           "load_suite", "measured_rates", "processes", "read_suite_file", "report_spec",
           "searchpath_overrides", "single_rate", "stacks", "suite_jobs", "suite_names",
           "suite_path", "suite_seeds_per_process"]


class SuiteError(ValueError):
    """A suite file entry that cannot be expanded; the message names the entry."""


@dataclass
class Job:
    """One run of a suite: its experiment, its overrides and where it writes."""

    experiment: str
    overrides: list[str]
    run_dir: Path
    runs_root: Path
    frames: int
    env_id: str
    kind: str  # "random", "learning" (the SAC family) or a loss of OWN_KINDS
    seed: int
    block: int = 0
    stacks: bool = False  # whether its seeds can share one process (train.py seeds=[...])
    agent: str = ""  # as the report names a cell's agent: algo.name[:variant]
    delay: str = ""  # the delay config's name

    @property
    def name(self) -> str:
        return " ".join(self.overrides)


def job_kind(loss: str) -> str:
    """``"random"``, ``"learning"`` (the SAC family) or a loss of :data:`OWN_KINDS`."""
    return "random" if loss == "none" else loss if loss in OWN_KINDS else "learning"


def suite_names() -> list[str]:
    return sorted(p.stem for p in (CONFIGS / "benchmark").glob("*.yaml"))


def _compose(overrides: list[str], hydra_config: bool = False):
    """The train config of ``overrides``; a :class:`SuiteError` naming them where Hydra
    cannot compose it (an unknown experiment or key, a value of the wrong type)."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    import torchrl_delay.training.config  # noqa: F401 (registers the config schemas)

    try:
        with initialize_config_dir(str(CONFIGS), version_base="1.3"):
            return compose("train", overrides=overrides, return_hydra_config=hydra_config)
    except (HydraException, OmegaConfBaseException) as error:
        raise SuiteError(f"overrides {' '.join(overrides)}: {first_lines(error)}") from None


def read_suite_file(path: Path):
    """The suite file's contents (an OmegaConf mapping with ``blocks``, a list of blocks,
    each a list of entries), or a :class:`SuiteError` naming the file and what is wrong."""
    from omegaconf.errors import OmegaConfBaseException
    from yaml import YAMLError

    if Path(path).is_dir():
        raise SuiteError(f"{path}: a folder; allowed: a suite file (YAML)")
    if not Path(path).is_file():
        raise SuiteError(f"{path}: no such file")
    try:
        suite = OmegaConf.load(path)
    except (YAMLError, OmegaConfBaseException, UnicodeDecodeError) as error:
        raise SuiteError(f"{path}: not readable as YAML ({first_lines(error)})") from None
    if not OmegaConf.is_dict(suite):
        raise SuiteError(f"{path}: got a {type(suite).__name__.replace('Config', '').lower()}"
                         f" or nothing; allowed: a mapping with blocks (a list of lists of "
                         "experiments)")
    blocks = suite.get("blocks")
    if not OmegaConf.is_list(blocks) or not blocks or not all(
            OmegaConf.is_list(block) and block for block in blocks):
        raise SuiteError(f"{path}: blocks: got {OmegaConf.to_container(suite).get('blocks')!r}"
                         "; allowed: a non-empty list of non-empty lists of experiments "
                         "(configs/experiment/<name>)")
    return suite


def expand(experiment: str, searchpath: list[str] = ()) -> list[list[str]]:
    """The override lists of an experiment's multirun, in Hydra's basic-sweeper order (the
    cartesian product of ``hydra.sweeper.params``, first key slowest); ``searchpath``:
    the suite's :func:`searchpath_overrides`."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    cfg = _compose([f"experiment={experiment}", *searchpath], hydra_config=True)
    params = OmegaConf.to_container(cfg.hydra.sweeper.params) or {}
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    choices = [[f"{o.get_key_element()}={value}" for value in o.sweep_string_iterator()]
               if o.is_sweep_override()
               else [f"{o.get_key_element()}={o.get_value_element_as_str()}"]
               for o in parsed]
    return [[f"experiment={experiment}", *combo] for combo in itertools.product(*choices)]


def composed(overrides: list[str]):
    """The train config of ``overrides`` as the recipe composes it: a plug-in's path made
    absolute, relative to the algo file that names it."""
    from omegaconf import open_dict

    from torchrl_delay.learners.registry import composed_plugin

    cfg = _compose(overrides, hydra_config=True)
    composed_plugin(cfg)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg


def _job(experiment: str, overrides: list[str], block: int, extra: list[str]) -> Job:
    from torchrl_delay.learners import learner_schema

    cfg = composed([*overrides, *extra])
    try:
        stacked = learner_schema(cfg.algo).seed_stack is not None
    except ConfigError as error:
        raise SuiteError(f"{' '.join(overrides)}: {error}") from None
    return Job(experiment=experiment, overrides=overrides, run_dir=REPO / cfg.run_dir,
               runs_root=REPO / cfg.runs_root, frames=int(cfg.total_frames),
               env_id=cfg.env.id, kind=job_kind(cfg.algo.learner), seed=int(cfg.seed),
               block=block, stacks=stacked, delay=str(cfg.delay.name),
               agent=agent_name(cfg.algo.name, OmegaConf.select(cfg, "variant")))


def _entry(entry, where: str) -> tuple[str, dict[str, list[str]]]:
    """A block entry: an experiment's name, or ``{experiment: name, only: {key: values}}``."""
    if isinstance(entry, str):
        return entry, {}
    entry = OmegaConf.to_container(entry) if OmegaConf.is_config(entry) else entry
    if not isinstance(entry, dict) or "experiment" not in entry or set(entry) - {
            "experiment", "only"}:
        raise SuiteError(f"{where}: got {entry!r}; allowed: an experiment name, or a mapping "
                         "with 'experiment' and optionally 'only' ({key: value or [values]})")
    if not isinstance(entry.get("only") or {}, dict):
        raise SuiteError(f"{where}: only: got {entry['only']!r}; allowed: a mapping "
                         "{key: value or [values]}")
    only = {key: [str(v) for v in (values if isinstance(values, list) else [values])]
            for key, values in (entry.get("only") or {}).items()}
    return entry["experiment"], only


def entry_label(name: str, only: dict[str, list[str]]) -> str:
    """An entry as lists name it: its experiment and the part of its multirun it takes."""
    return " ".join([name, *(f"{key}={','.join(values)}" for key, values in only.items())])


def entry_jobs(entry, block: int, where: str, extra: list[str] = ()
               ) -> tuple[str, dict[str, list[str]], list[Job]]:
    """An entry's experiment, its ``only`` selection and the jobs it selects (with the
    ``extra`` overrides every job of the sweep gets)."""
    name, only = _entry(entry, where)
    combos = expand(name, [e for e in extra if e.startswith("hydra.searchpath=")])
    keys = {item.split("=", 1)[0] for combo in combos for item in combo}
    clash = sorted({e.split("=", 1)[0].lstrip("+~") for e in extra} & keys)
    if clash:  # the jobs would all write one run folder, or run another experiment
        raise SuiteError(f"{where}: the overrides {', '.join(clash)} are set by {name}'s own "
                         f"sweep; allowed: overrides of keys {name} does not sweep")
    unknown = sorted(set(only) - keys)
    if unknown:
        raise SuiteError(f"{where}: only: {', '.join(unknown)} is not swept or set by {name}; "
                         f"allowed: {', '.join(sorted(keys - {'experiment'}))}")
    chosen = [c for c in combos if all(dict(i.split("=", 1) for i in c)[key] in values
                                       for key, values in only.items())]
    if not chosen:
        raise SuiteError(f"{where}: only: {only} selects no job of {name}")
    return name, only, [_job(name, combo, block, list(extra)) for combo in chosen]


def suite_path(suite: str | Path) -> Path:
    """A suite's file: ``configs/benchmark/<suite>.yaml``, or a path to a YAML file."""
    path = Path(suite)
    if path.suffix in (".yaml", ".yml"):
        return path
    if suite not in suite_names():
        raise SuiteError(f"got {suite!r}; allowed: {', '.join(suite_names())} "
                         "(configs/benchmark/*.yaml) or a path to a suite file")
    return CONFIGS / "benchmark" / f"{suite}.yaml"


def searchpath_overrides(path: Path) -> list[str]:
    """The suite's ``config_dirs`` (config folders beside ``configs/``, such as an agent's
    defined outside the library; paths from the repository root) as the override that adds
    them to Hydra's search path, for composing its jobs and for running them."""
    dirs = read_suite_file(path).get("config_dirs") or []
    missing = [d for d in dirs if not (REPO / d).is_dir()]
    if missing:
        raise SuiteError(f"{path.name}: config_dirs: {', '.join(missing)} is not a folder; "
                         "allowed: config folders, as paths from the repository root")
    if not dirs:
        return []
    return [f"hydra.searchpath=[{','.join(f'file://{(REPO / d).resolve()}' for d in dirs)}]"]


def suite_seeds_per_process(path: Path) -> int:
    """The suite's ``seeds_per_process`` (how many seeds of a SAC-family cell share one
    process when the sweep is not told otherwise); 1 where it sets none."""
    value = read_suite_file(path).get("seeds_per_process", 1)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SuiteError(f"{path.name}: seeds_per_process: got {value!r}; allowed: an "
                         "integer >= 1")
    return value


def stacks(jobs: list[Job], seeds_per_process: int) -> bool:
    """Whether these jobs' seeds share processes (``seeds=[...]``): more than one seed a
    process is asked for and every job's agent names a seed stack."""
    return seeds_per_process > 1 and all(job.stacks for job in jobs)


def processes(jobs: list[Job], seeds_per_process: int) -> list[list[Job]]:
    """The jobs as the multirun's processes: seeds that share all other overrides, up to
    ``seeds_per_process`` to one, in the multirun's order; only agents whose seeds share
    one stacked update (the SAC family, DC/AC) stack (:func:`stacks`)."""
    if not stacks(jobs, seeds_per_process):
        return [[job] for job in jobs]
    groups: dict[tuple[str, ...], list[Job]] = {}
    for job in jobs:
        groups.setdefault(tuple(o for o in job.overrides if not o.startswith("seed=")),
                          []).append(job)
    return [group[i:i + seeds_per_process] for group in groups.values()
            for i in range(0, len(group), seeds_per_process)]


def frames_done(job: Job) -> int | None:
    """Frames a resumable job has behind it: its last checkpoint's progress file, or the
    checkpoint itself where the progress file is missing or older (a process stopped
    between writing the two); 0 without a checkpoint; None where a checkpoint is there but
    neither tells its frames."""
    from torchrl_delay.training.loop import PROGRESS_NAME

    path, checkpoint = job.run_dir / PROGRESS_NAME, job.run_dir / "checkpoint.pt"
    if not checkpoint.exists():
        return 0
    if path.exists() and path.stat().st_mtime_ns >= checkpoint.stat().st_mtime_ns:
        return int(json.loads(path.read_text())["frames"])
    import pickle

    import torch

    try:
        return int(torch.load(checkpoint, map_location="cpu", weights_only=False)["frames"])
    except (OSError, EOFError, RuntimeError, KeyError, TypeError, pickle.UnpicklingError):
        return None


def estimate_s(unit: list[Job], rates: dict[tuple[str, str, int], float]) -> float:
    """Seconds one process takes: its frames left at the measured speed of processes of
    that many seeds (else the single-seed speed, as if run one after the other)."""
    job = unit[0]
    rate = rates.get((job.env_id, job.kind, len(unit)))
    rate = rate if rate is not None else single_rate(job.env_id, job.kind, rates) / len(unit)
    return 1.1 * max(job.frames - (frames_done(job) or 0) for job in unit) / rate + 30.0


def load_suite(path: Path, extra: list[str] = ()
               ) -> list[tuple[str, dict[str, list[str]], list[Job]]]:
    """The suite's entries in order, each as (experiment, only, its jobs not listed
    earlier); ``extra``: overrides for every job (the suite's search path first)."""
    suite = read_suite_file(path)
    unknown = sorted(set(suite) - {"blocks", "report", "config_dirs", "seeds_per_process"})
    if unknown:
        raise SuiteError(f"{path.name}: unknown key {', '.join(map(str, unknown))}; allowed: "
                         "blocks, report (what report.py reads), config_dirs, "
                         "seeds_per_process")
    suite_seeds_per_process(path)
    extra = [*searchpath_overrides(path), *extra]
    entries, seen = [], set()
    for index, block in enumerate(suite.blocks):
        for entry in block:
            name, only, jobs = entry_jobs(entry, index, f"{path.name}, block {index}", extra)
            entries.append((name, only, [j for j in jobs if j.run_dir not in seen]))
            seen.update(job.run_dir for job in jobs)
    return entries


def suite_jobs(suite: str | Path) -> list[Job]:
    """Every job of a suite, in the suite's order (the sweep's, but for the runs it
    resumes first)."""
    return [job for _, _, jobs in load_suite(suite_path(suite)) for job in jobs]


def report_spec(suite: str | Path) -> dict[str, Any]:
    """The suite file's ``report`` section."""
    path = suite_path(suite)
    spec = OmegaConf.to_container(read_suite_file(path)).get("report")
    if spec is None:
        raise SuiteError(f"{path.name} has no report section")
    return spec


def measured_rates(results_root: Path) -> dict[tuple[str, str, int], float]:
    """Median steps/s (``store.run_rate``) of each seed of the finished runs, per (env id,
    kind, seeds in its process): a seed stacked K at a time counts its process's wall
    clock."""
    rates: dict[tuple[str, str, int], list[float]] = {}
    for record in load_results(results_root):
        summary = record["summary"]
        key = (summary["env"], job_kind(record["config"]["algo"].get("learner",
                                                        record["config"]["algo"].get("loss"))),
               len(summary.get("process_seeds") or [0]))
        rate = run_rate(summary)
        if rate is not None:
            rates.setdefault(key, []).append(rate)
    return {key: statistics.median(values) for key, values in rates.items()}


def update_cost_ratio(kind: str, path: Path = UPDATE_COSTS) -> float:
    """How many SAC-family updates one update of ``kind`` costs, as measured; 1 for the SAC
    family or where nothing is measured."""
    if kind in ("learning", "random") or not path.exists():
        return 1.0
    rows = [r for r in json.loads(path.read_text())["rows"] if r["loss"] == kind]
    return statistics.median(r["ratio_to_bpql"] for r in rows) if rows else 1.0


def single_rate(env_id: str, kind: str, rates: dict[tuple[str, str, int], float]) -> float:
    """Steps/s of one seed of ``kind`` on ``env_id`` in a process of its own: measured where
    such a run has finished, else the SAC family's over the measured update-cost ratio."""
    measured = rates.get((env_id, kind, 1))
    if measured is not None:
        return measured
    if kind == "random":
        return DEFAULT_RATE["random"]
    return rates.get((env_id, "learning", 1), DEFAULT_RATE["learning"]) / update_cost_ratio(kind)
