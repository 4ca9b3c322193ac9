"""Train an agent under random delays: `python recipes/train.py [algo=...] [env=...] ...`.

Hydra composes ``configs/train.yaml`` with one file per algorithm (``configs/algo``),
environment (``configs/env``) and delay process (``configs/delay``); any key can be set on
the command line. The run folder (``run_dir``) receives the resolved config, Hydra's record
of the composition (``.hydra/config.yaml``, ``.hydra/overrides.yaml``), the logger's
metrics, ``evaluations.json``, ``checkpoint.pt``, ``policy.pt`` and ``summary.json``; all of
it only once the run is this process's (not while another process trains it, not when the
config is refused). A killed run resumes from its last checkpoint when started again, with
the same values (a different one is refused, naming it; a larger ``total_frames`` extends
it); a finished one is skipped. Sweeps: ``python recipes/train.py -m seed=0,1,2
algo=bpql,conservative_bpql``. Several seeds in one process, each its own run (the same
folders and files as ``seed=k``), with one stacked update for all: ``python
recipes/train.py seeds=[0,1,2,3,4]``.

A mistake in the config, a run folder in use or not the run's, or a file that cannot be
written is one line on stderr and exit status 2; Ctrl-C says where the checkpoint stands
(exit status 130). ``TORCHRL_DELAY_TRACEBACK=1`` shows the traceback of either.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_delay.checks import report_user_errors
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
            allowed = sorted(p.stem for p in (CONFIGS / group).glob("*.yaml"))
            raise ConfigError(f"{group}: got {choice!r}; allowed: {', '.join(allowed)}")


def run(cfg: DictConfig) -> list[dict]:
    check_groups(cfg)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    check_seed_overrides(cfg)
    validate(resolved)
    if cfg.get("seeds") is None:
        return [train(resolved, hydra_files(cfg))]
    # each seed's config is its single-seed run's: seed=k, its own run_dir
    merged = [OmegaConf.merge(cfg, {"seed": seed, "seeds": None}) for seed in cfg.seeds]
    return train_seeds([OmegaConf.to_container(c, resolve=True) for c in merged],
                       [hydra_files(c) for c in merged])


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
    main()
