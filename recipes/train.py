"""Train an agent under random delays: `python recipes/train.py [algo=...] [env=...] ...`.

Hydra composes ``configs/train.yaml`` with one file per algorithm (``configs/algo``),
environment (``configs/env``) and delay process (``configs/delay``); any key can be set on
the command line. The run folder (``run_dir``) receives the resolved config, the logger's
metrics, ``evaluations.json``, ``checkpoint.pt``, ``policy.pt`` and ``summary.json``.
A killed run resumes from its last checkpoint when started again; a finished one is
skipped. Sweeps: ``python recipes/train.py -m seed=0,1,2 algo=bpql,conservative_bpql``.
Several seeds in one process, each its own run (the same folders and files as ``seed=k``),
with one stacked update for all: ``python recipes/train.py seeds=[0,1,2,3,4]``.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_delay.training import train, train_seeds, validate
from torchrl_delay.training.config import ConfigError

#: what Hydra writes into the run folder before the recipe sees the config
HYDRA_FILES = {".hydra", "train.log"}


def remove_hydra_only_folder(folder: Path) -> bool:
    """Removes ``folder`` if it holds nothing but what Hydra wrote (a run that never
    started); a folder with a run's own files in it is left as it is. True if removed."""
    if not folder.is_dir() or not {p.name for p in folder.iterdir()} <= HYDRA_FILES:
        return False
    logging.shutdown()  # Hydra's file handler holds train.log open
    shutil.rmtree(folder)
    return True


@hydra.main(config_path="../configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        validate(OmegaConf.to_container(cfg, resolve=True))
    except ConfigError:  # a rejected run leaves no folder behind
        remove_hydra_only_folder(Path(HydraConfig.get().runtime.output_dir))
        raise
    if cfg.get("seeds") is None:
        summaries = [train(OmegaConf.to_container(cfg, resolve=True))]
    else:  # each seed's config is its single-seed run's: seed=k, its own run_dir
        summaries = train_seeds([
            OmegaConf.to_container(OmegaConf.merge(cfg, {"seed": seed, "seeds": None}),
                                   resolve=True)
            for seed in cfg.seeds])
    for summary in summaries:
        final = summary["final_eval_return"]
        final = "no evaluation" if final is None else f"final evaluation return {final:.1f}"
        print(f"{summary['algo']} on {summary['env']}, seed {summary['seed']}: "
              f"{summary['frames']} frames, {final}")


if __name__ == "__main__":
    main()
