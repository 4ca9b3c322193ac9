"""Train an agent under random delays: `python recipes/train.py [algo=...] [env=...] ...`.

Hydra composes ``configs/train.yaml`` with one file per algorithm (``configs/algo``),
environment (``configs/env``) and delay process (``configs/delay``); any key can be set on
the command line. The run folder (``run_dir``) receives the resolved config, the logger's
metrics, ``evaluations.json``, ``checkpoint.pt``, ``policy.pt`` and ``summary.json``.
A killed run resumes from its last checkpoint when started again; a finished one is
skipped. Sweeps: ``python recipes/train.py -m seed=0,1,2 algo=bpql,conservative_bpql``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig, OmegaConf

from torchrl_delay.training import train


@hydra.main(config_path="../configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    summary = train(OmegaConf.to_container(cfg, resolve=True))
    final = summary["final_eval_return"]
    final = "no evaluation" if final is None else f"final evaluation return {final:.1f}"
    print(f"{summary['algo']} on {summary['env']}: {summary['frames']} frames, {final}, "
          f"run folder {cfg.run_dir}")


if __name__ == "__main__":
    main()
