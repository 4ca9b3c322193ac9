"""What the critic-first update order costs: the recipe's update alone, joint against
sequential, interleaved.

``python benchmarks/update_order_cost.py [--repeats 12] [--updates 50]``

BPQL on HalfCheetah-v5 under a constant delay of 5, the paper's sizes (256x256, batch 256),
one thread. Two ``Run`` objects, identical but for ``update_order``, each with 1500 random
transitions in its buffer; repeat by repeat each runs ``--updates`` updates, alternating, so
that drift on a noisy machine hits both alike. Writes
``benchmarks/results/update_order_cost.json`` and ``.md`` (medians, ms per update).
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
from torchrl.envs.utils import RandomPolicy

from torchrl_delay.training import validate
from torchrl_delay.training.loop import Run

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results"
ORDERS = ("joint", "sequential")


def _run(order: str) -> Run:
    overrides = ["experiment=paper", "algo=bpql", "env=half_cheetah", "delay=constant",
                 f"update_order={order}", f"run_dir=/tmp/update_order_cost/{order}",
                 "logger=none", "buffer_size=10000"]
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("train", overrides=overrides), resolve=True)
    run = Run(validate(cfg))
    with torch.no_grad():
        run.writer.extend(run.env.rollout(1500, RandomPolicy(run.env.full_action_spec),
                                          break_when_any_done=False))
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=12)
    parser.add_argument("--updates", type=int, default=50)
    args = parser.parse_args()
    for name in ("repeats", "updates"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: got {getattr(args, name)}; allowed: an integer >= 1")
    torch.set_num_threads(1)
    runs = {order: _run(order) for order in ORDERS}
    times: dict[str, list[float]] = {order: [] for order in ORDERS}
    for _ in range(args.repeats):
        for order, run in runs.items():
            start = time.perf_counter()
            run.update(args.updates)
            times[order].append(1e3 * (time.perf_counter() - start) / args.updates)
    medians = {order: statistics.median(values) for order, values in times.items()}
    ratio = medians["sequential"] / medians["joint"]
    result = {"benchmark": "update_order_cost", "env": "HalfCheetah-v5", "max_delay": 5,
              "hidden": [256, 256], "batch_size": 256, "threads": 1, "device": "cpu",
              "repeats": args.repeats, "updates": args.updates, "torch": torch.__version__,
              "machine": platform.processor() or platform.machine(),
              "ms_per_update": times, "median_ms": medians, "sequential / joint": ratio}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "update_order_cost.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = ["# The update order's cost: BPQL's update alone, HalfCheetah-v5, 256x256, "
             "batch 256, 1 thread, CPU", "",
             f"Median of {args.repeats} interleaved repeats of {args.updates} updates "
             "(`python benchmarks/update_order_cost.py`).", "",
             "| update_order | ms/update |", "|---|---:|",
             *[f"| {order} | {medians[order]:.2f} |" for order in ORDERS], "",
             f"- sequential / joint (time per update): {ratio:.3f}", ""]
    (RESULTS / "update_order_cost.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
