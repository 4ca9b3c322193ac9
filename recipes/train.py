"""Train an agent under random delays: `python recipes/train.py [algo=...] [env=...] ...`.

Hydra composes ``configs/train.yaml`` with one file per algorithm (``configs/algo``),
environment (``configs/env``) and delay process (``configs/delay``); any key can be set on
the command line. The run folder (``run_dir``) receives the resolved config, Hydra's record
of the composition (``.hydra/config.yaml``, ``.hydra/overrides.yaml``), the logger's
metrics, ``evaluations.json``, ``checkpoint.pt``, ``policy.pt`` and ``summary.json``; all of
it only once the run is this process's (not while another process trains it, not when the
config is refused). A killed run resumes from its last checkpoint when started again, with
the same values (a different one is refused, naming it; another ``total_frames``, not below
the frames it has, extends or shortens it, and says which); a finished one is skipped.
Sweeps: ``python recipes/train.py -m seed=0,1,2 algo=bpql,conservative_bpql``. Several
seeds in one process, each its own run (the same folders and files as ``seed=k``), with one
stacked update for all: ``python
recipes/train.py seeds=[0,1,2,3,4]``.

A mistake in the config, a run folder in use or not the run's, or a file that cannot be
written is one line on stderr and exit status 2; Ctrl-C says where the checkpoint stands
(exit status 130). ``TORCHRL_DELAY_TRACEBACK=1`` shows the traceback of either.
"""

from __future__ import annotations

import itertools
import re
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_delay.checks import first_lines, report_user_errors
from torchrl_delay.learners.registry import composed_plugin
from torchrl_delay.training import train, train_seeds, validate
from torchrl_delay.training.config import ConfigError


def hydra_files(cfg: DictConfig) -> dict[str, str]:
    """What Hydra would have written into the run folder: the composed config (resolved)
    and the command line's overrides."""
    overrides = list(HydraConfig.get().overrides.task)
    return {".hydra/config.yaml": OmegaConf.to_yaml(cfg, resolve=True),
            ".hydra/overrides.yaml": OmegaConf.to_yaml(OmegaConf.create(overrides))}


def check_seed_overrides(cfg: DictConfig) -> None:
    """``seeds=[...]`` names the runs' seeds; a ``seed=`` beside it would be ignored."""
    given = [o for o in HydraConfig.get().overrides.task
             if o.split("=", 1)[0].lstrip("+~") == "seed"]
    if cfg.get("seeds") is not None and given:
        raise ConfigError(f"seed: got {given[0]!r} beside seeds={list(cfg.seeds)}; allowed: "
                          "one of them (seeds=[...] runs each of its seeds)")


CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def check_groups(cfg: DictConfig) -> None:
    """A group option must be one of its files: ``algo=bpql_schema`` picks the bare schema that
    the files instantiate, with its mandatory values unset."""
    for group in ("algo", "env", "delay"):
        node = cfg.get(group)
        if node is None or any(OmegaConf.is_missing(node, key) for key in node):
            choice = HydraConfig.get().runtime.choices.get(group)
            dirs = [Path(s.path) for s in HydraConfig.get().runtime.config_sources
                    if s.schema == "file"]
            raise ConfigError(f"{group}: got {choice!r}; allowed: "
                              f"{', '.join(group_files(group, dirs))}")


def group_files(group: str, dirs: list[Path]) -> list[str]:
    """The options of a config group: its files in every folder Hydra composes from."""
    return sorted({p.stem for folder in dirs for p in (folder / group).glob("*.yaml")})


def resolved(cfg: DictConfig) -> dict:
    """The composed config's values, interpolations resolved; one that names a key the
    config lacks (an algo file without ``name``, which ``run_dir`` reads) is one line."""
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.to_container(cfg, resolve=True)
    except OmegaConfBaseException as error:
        raise ConfigError(f"{error.full_key or 'config'}: {first_lines(error)}") from None


def run(cfg: DictConfig) -> list[dict]:
    """Validates the composed config once and trains what it names: one run, or each seed
    of ``seeds=[...]`` (each seed's config validated once, as its own run)."""
    check_groups(cfg)
    check_seed_overrides(cfg)
    composed_plugin(cfg)  # a plugin's file, relative to the algo file that names it
    if cfg.get("seeds") is None:
        return [train(validate(resolved(cfg)), hydra_files(cfg))]
    # each seed's config is its single-seed run's: seed=k, its own run_dir
    merged = [OmegaConf.merge(cfg, {"seed": seed, "seeds": None}) for seed in cfg.seeds]
    return train_seeds([validate(resolved(c)) for c in merged],
                       [hydra_files(c) for c in merged])


#: Hydra's own flags that take a value, and those after which nothing is composed here
HYDRA_VALUE_FLAGS = {"-cd", "--config-dir", "-cp", "--config-path", "-cn", "--config-name",
                     "-p", "--package", "--cfg", "-c", "--experimental-rerun"}
HYDRA_INFO_FLAGS = {"-h", "--help", "--hydra-help", "--info", "-i", "--cfg", "-c", "--version",
                    "-sc", "--shell-completion", "--experimental-rerun"}


def check_command_line(argv: list[str]) -> None:
    """Composes the command line's overrides as Hydra will, before Hydra runs, so that what
    Hydra would print as several lines (an unknown key, a value of the wrong type, a group
    option that does not exist) is one line naming it; with ``-m``, every job of the
    command line's sweep is composed and checked before the first one trains."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if HYDRA_INFO_FLAGS & set(argv):
        return
    overrides, flags, index = [], {}, 0
    while index < len(argv):
        arg = argv[index]
        if arg in HYDRA_VALUE_FLAGS and index + 1 < len(argv):
            flags[arg], index = argv[index + 1], index + 2
            continue
        if not arg.startswith("-"):
            overrides.append(arg)
        index += 1
    config_dir = flags.get("-cd") or flags.get("--config-dir")
    if config_dir:
        overrides.append(f"hydra.searchpath=[file://{Path(config_dir).resolve()}]")
    name = flags.get("-cn") or flags.get("--config-name") or "train"
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
        choices = [[f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()]
                   if o.is_sweep_override() else [o.input_line] for o in parsed]
        multirun = "-m" in argv or "--multirun" in argv
        jobs = itertools.product(*choices) if multirun else [overrides]
        with initialize_config_dir(str(CONFIGS), version_base="1.3"):
            for job in jobs:
                cfg = compose(name, overrides=list(job), return_hydra_config=multirun)
                if multirun:  # a later job's mistake, found before the first one trains
                    check_job(cfg, list(job))
    except (HydraException, OmegaConfBaseException) as error:
        dirs = [Path(config_dir).resolve(), CONFIGS] if config_dir else [CONFIGS]
        raise ConfigError(f"overrides: {first_lines(error)}{_group_choices(error, dirs)}"
                          ) from None


def check_job(cfg: DictConfig, job: list[str]) -> None:
    """One job of a sweep (composed with its ``hydra`` node): its config checked as its run
    will check it."""
    from omegaconf import open_dict
    from omegaconf.errors import OmegaConfBaseException

    try:
        composed_plugin(cfg)
        with open_dict(cfg):
            del cfg["hydra"]
        validate(OmegaConf.to_container(cfg, resolve=True))
    except ConfigError as error:
        raise ConfigError(f"{' '.join(job)}: {error}") from None
    except OmegaConfBaseException:
        return  # the run names it, as for one run (a bare schema's missing values)


def _group_choices(error: BaseException, dirs: list[Path]) -> str:
    """For ``Could not find 'algo/bpq'``: the group's options (its config files, in
    ``configs/`` and the ``-cd`` folder)."""
    found = re.search(r"Could not find '(\w+)/", str(error))
    files = group_files(found.group(1), dirs) if found else []
    return f"; allowed: {', '.join(files)}" if files else ""


@hydra.main(config_path="../configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    with report_user_errors():  # the user's to fix: one line, no traceback
        summaries = run(cfg)
    for summary in summaries:
        final = summary["final_eval_return"]
        final = "no evaluation" if final is None else f"final evaluation return {final:.1f}"
        print(f"{summary['algo']} on {summary['env']}, seed {summary['seed']}: "
              f"{summary['frames']} frames, {final}")


if __name__ == "__main__":
    with report_user_errors():
        check_command_line(sys.argv[1:])
    main()
