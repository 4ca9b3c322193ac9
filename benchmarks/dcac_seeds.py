"""DC/AC's update through its loss against the seed stack at 1, 2 and K seeds, side by side.

``python benchmarks/dcac_seeds.py [--seeds 5] [--repeats 5] [--updates 10] [--env hopper]``

The ways to take DC/AC's update on the same replay buffers, each on one thread:

- ``loss``: :class:`~torchrl_delay.objectives.DCACLoss` through ``Run.update`` (one seed);
- ``stack``: :class:`~torchrl_delay.objectives.dcac_stack.DCACSeedStack` at one seed (what
  a single-seed run does not take: the cost of stacking itself), at two and at K seeds
  (``seeds=[...]``: one stacked update for all),
  through the train loop's ``stacked_updates``, sampling and noise draws included.

The runs are the falls suite's DC/AC cells (``configs/experiment/bench_falls_dcac.yaml``:
Table 4's learner choices, α fixed at 0.2, one summed step) on the paper's sizes (256x256,
batch 256) at Δmax 5 and 10, their buffers filled by the recipe's collector under random
actions. Repeat by repeat the three alternate, so that drift on a noisy machine hits all
alike. Writes ``benchmarks/results/dcac_seeds.json`` and ``.md`` (medians; ms a seed's
update is the time of one update over the seeds it updates).
"""

from __future__ import annotations

import functools
import statistics
import time
from pathlib import Path

from one_thread import filled_run, parse, write

from torchrl_delay.objectives.dcac_stack import DCACSeedStack
from torchrl_delay.training.segments import stacked_updates


def measure(env: str, max_delay: int, seeds: int, repeats: int, updates: int) -> list[dict]:
    runs = [filled_run(["algo=dcac", "+learner=table4", "fixed_alpha=true", f"env={env}",
                  f"delay.high={max_delay}", f"seed={k}"],
                 Path(f"/tmp/torchrl_delay_dcac_seeds/{env}{max_delay}/{k}"), 3000)
            for k in range(seeds)]
    for run in runs:
        run.take_own_rng()
    train = runs[0].train

    def stack(members):
        built = DCACSeedStack([run.loss for run in members], lr=train.lr, tau=train.tau,
                              sequential=train.update_order == "sequential")
        built.load([run.loss for run in members], [run.optimizer for run in members])
        return built

    ways = {("loss", 1): lambda n: runs[0].update(n)}
    for count in sorted({1, min(2, seeds), seeds}):
        ways[("stack", count)] = functools.partial(stacked_updates, stack(runs[:count]),
                                                   runs[:count])
    for way in ways.values():  # warm-up
        way(1)
    times: dict[tuple[str, int], list[float]] = {key: [] for key in ways}
    for _ in range(repeats):
        for key, way in ways.items():
            start = time.perf_counter()
            way(updates)
            times[key].append(1e3 * (time.perf_counter() - start) / updates)
    base = statistics.median(times[("loss", 1)])
    rows = []
    for (path, count), values in times.items():
        median = statistics.median(values)
        rows.append({"env": train.env.id, "max_delay": max_delay, "path": path,
                     "seeds": count, "ms_per_update": median,
                     "ms_per_seed_update": median / count,
                     "seed_updates_per_s_vs_loss": base / (median / count), "ms": values})
    return rows


def main() -> None:
    args = parse(__doc__.split("\n\n")[0], {"seeds": 5, "repeats": 5, "updates": 10},
                 env="hopper")
    rows = [row for delta in (5, 10)
            for row in measure(args.env, delta, args.seeds, args.repeats, args.updates)]
    lines = [f"DC/AC's update on {rows[0]['env']} (256x256, batch 256, one thread, the falls "
             "suite's learner choices): through its loss, and through the seed stack at 1, 2 and "
             f"{args.seeds} seeds; medians of {args.repeats} interleaved repeats of "
             f"{args.updates} updates (`python benchmarks/dcac_seeds.py`).", "",
             "| Δmax | update | seeds | ms an update | ms a seed's update | seed updates/s "
             "against the loss |", "|---:|---|---:|---:|---:|---:|"]
    lines += [f"| {r['max_delay']} | {r['path']} | {r['seeds']} | {r['ms_per_update']:.1f} | "
              f"{r['ms_per_seed_update']:.1f} | {r['seed_updates_per_s_vs_loss']:.2f} |"
              for r in rows]
    write("dcac_seeds", {"repeats": args.repeats, "updates": args.updates}, rows, lines,
          args.context)


if __name__ == "__main__":
    main()
