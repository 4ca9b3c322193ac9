"""What the one-thread update benchmarks share: a replay-filled ``Run``, their command line
(counts, ``--env``, ``--context``), and their result files (JSON beside a Markdown table)."""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_delay.training import validate
from torchrl_delay.training.loop import Run, start_collector

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: what every result file says of its setting
SETTING = {"hidden": [256, 256], "batch_size": 256, "threads": 1}


def filled_run(overrides: list[str], folder: Path, frames: int) -> Run:
    """The recipe's Run on the paper's sizes (HalfCheetah-v5, uniform delays from 1, one
    summed step, unless ``overrides`` say otherwise), its buffer filled by its collector."""
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("train", overrides=[
            "experiment=paper", "env=half_cheetah", "delay.low=1", "update_order=joint",
            "logger=none", "progress=false", f"run_dir={folder}", *overrides]), resolve=True)
    run = Run(validate(cfg))
    batches = iter(start_collector(run))
    while run.writer.collected < frames:
        run.writer.extend(next(batches))
    return run


def parse(description: str, counts: dict[str, int], env: str | None = None,
          flags: dict[str, str] | None = None) -> argparse.Namespace:
    """The command line: each of ``counts`` an integer >= 1 (its default given), ``--env``
    one of configs/env (where ``env`` gives its default), the on/off ``flags`` (name: help)
    and ``--context``; a bad value stops with one line naming the argument. Sets torch to
    one thread."""
    parser = argparse.ArgumentParser(description=description)
    for name, default in counts.items():
        parser.add_argument(f"--{name}", type=int, default=default)
    for name, help_text in (flags or {}).items():
        parser.add_argument(f"--{name}", action="store_true", help=help_text)
    if env is not None:
        parser.add_argument("--env", default=env, help=f"configs/env/<name> (default {env})")
    parser.add_argument("--context", default="",
                        help="what else ran on the machine, written beside the numbers")
    args = parser.parse_args()
    for name in counts:
        if getattr(args, name) < 1:
            parser.error(f"--{name}: got {getattr(args, name)}; allowed: an integer >= 1")
    if env is not None:
        envs = sorted(path.stem for path in (ROOT / "configs" / "env").glob("*.yaml"))
        if args.env not in envs:
            parser.error(f"--env: got {args.env!r}; allowed: {', '.join(envs)}")
    torch.set_num_threads(1)
    return args


def write(name: str, meta: dict, rows: list[dict], lines: list[str], context: str) -> None:
    """``results/<name>.json`` (``meta`` with the setting, versions and machine, and
    ``rows``) and ``results/<name>.md`` (``lines``, the context after the first); prints
    the table."""
    meta = {"benchmark": name, **SETTING, **meta, "torch": torch.__version__,
            "machine": platform.processor() or platform.machine(), "context": context}
    if context:
        lines = [lines[0] + f" Context: {context}.", *lines[1:]]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows},
                                                     indent=1) + "\n")
    (RESULTS / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
