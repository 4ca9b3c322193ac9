"""Milliseconds per update of each learner, side by side with BPQL's, on one thread.

HalfCheetah-v5 under uniform delays {1..Δmax}, the paper's networks (256x256, batch 256),
the train recipe's own update (``Run.update``: sample, losses, one Adam step, soft update)
on a buffer filled by the recipe's collector. Agents: conservative-BPQL (the baseline),
DC/AC at Δmax 5 and 10 (its update resamples Δmax actions along each sub-trajectory) and
VDPO at Δmax 5 (its reference SAC plus the transformer's reconstruction and KL terms).
Interleaved repeat by repeat, so that the machine's drift hits every agent alike; medians.
The sweep reads the ratios to cost the runs of a kind that has not finished yet.

    python benchmarks/update_cost.py             # 5 repeats of 20 updates
    python benchmarks/update_cost.py --quick     # a smoke run

Writes benchmarks/results/update_cost.json and .md.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_delay.training.loop import Run, start_collector

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
AGENTS = [  # (label, loss, Δmax, overrides)
    ("conservative_bpql", "bpql", 5, ["algo=conservative_bpql"]),
    ("dcac", "dcac", 5, ["algo=dcac"]),
    ("dcac", "dcac", 10, ["algo=dcac", "delay.high=10"]),
    ("vdpo", "vdpo", 5, ["algo=vdpo"]),
]


def _run(overrides: list[str], folder: Path, frames: int) -> Run:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("train", overrides=[
            "experiment=paper", "env=half_cheetah", "delay.low=1", "update_order=joint",
            "logger=none", "progress=false", f"run_dir={folder}", *overrides]), resolve=True)
    run = Run(cfg)
    batches = iter(start_collector(run))
    while run.writer.collected < frames:
        run.writer.extend(next(batches))
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--context", default="",
                        help="what else ran on the machine, written beside the numbers")
    args = parser.parse_args()
    repeats, updates = (2, 2) if args.quick else (args.repeats, args.updates)
    torch.set_num_threads(1)
    tmp = Path("/tmp/torchrl_delay_update_cost")
    runs = {(label, delta): _run(overrides, tmp / f"{label}{delta}", 2000)
            for label, _, delta, overrides in AGENTS}
    seconds: dict[tuple[str, int], list[float]] = {key: [] for key in runs}
    for run in runs.values():  # warm-up
        run.update(1)
    for _ in range(repeats):
        for key, run in runs.items():
            start = time.perf_counter()
            run.update(updates)
            seconds[key].append((time.perf_counter() - start) / updates)
    base = statistics.median(seconds[("conservative_bpql", 5)])
    rows = [{"agent": label, "loss": loss, "max_delay": delta,
             "ms_per_update": 1e3 * statistics.median(seconds[(label, delta)]),
             "ratio_to_bpql": statistics.median(seconds[(label, delta)]) / base,
             "repeats": repeats, "updates_per_repeat": updates}
            for label, loss, delta, _ in AGENTS]
    meta = {"machine": platform.processor() or platform.machine(), "torch": torch.__version__,
            "threads": 1, "env": "HalfCheetah-v5", "hidden": [256, 256], "batch_size": 256,
            "context": args.context}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "update_cost.json").write_text(json.dumps({"meta": meta, "rows": rows},
                                                         indent=1) + "\n")
    lines = ["Milliseconds per update (HalfCheetah-v5, 256x256, batch 256, one thread; "
             f"median of {repeats} interleaved repeats of {updates} updates; "
             "`python benchmarks/update_cost.py`)."
             + (f" Context: {args.context}." if args.context else ""), "",
             "| agent | Δmax | ms / update | × conservative-BPQL |", "|---|---:|---:|---:|"]
    lines += [f"| {r['agent']} | {r['max_delay']} | {r['ms_per_update']:.1f} | "
              f"{r['ratio_to_bpql']:.2f} |" for r in rows]
    (RESULTS / "update_cost.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
