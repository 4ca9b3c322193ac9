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

import statistics
import time
from pathlib import Path

from one_thread import filled_run, parse, write

AGENTS = [  # (label, loss, Δmax, overrides)
    ("conservative_bpql", "bpql", 5, ["algo=conservative_bpql"]),
    ("dcac", "dcac", 5, ["algo=dcac"]),
    ("dcac", "dcac", 10, ["algo=dcac", "delay.high=10"]),
    ("vdpo", "vdpo", 5, ["algo=vdpo"]),
]


def main() -> None:
    args = parse(__doc__.split("\n\n")[0], {"repeats": 5, "updates": 20},
                 flags={"quick": "a smoke run (2 repeats of 2 updates)"})
    repeats, updates = (2, 2) if args.quick else (args.repeats, args.updates)
    tmp = Path("/tmp/torchrl_delay_update_cost")
    runs = {(label, delta): filled_run(overrides, tmp / f"{label}{delta}", 2000)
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
    lines = ["Milliseconds per update (HalfCheetah-v5, 256x256, batch 256, one thread; "
             f"median of {repeats} interleaved repeats of {updates} updates; "
             "`python benchmarks/update_cost.py`).", "",
             "| agent | Δmax | ms / update | × conservative-BPQL |", "|---|---:|---:|---:|"]
    lines += [f"| {r['agent']} | {r['max_delay']} | {r['ms_per_update']:.1f} | "
              f"{r['ratio_to_bpql']:.2f} |" for r in rows]
    write("update_cost", {"env": "HalfCheetah-v5"}, rows, lines, args.context)


if __name__ == "__main__":
    main()
