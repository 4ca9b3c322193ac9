"""DC/AC's resampling chain cut at n against the full chain: time and equality, side by side.

``python benchmarks/dcac_chain.py [--repeats 7] [--updates 10] [--env hopper]``

DC/AC's loss resamples ã_i along each sub-trajectory of Δmax steps, step i on the samples
whose terms read it (i < n) alone (:meth:`DCACLoss._resample`). This runs the loss and its
backward pass on one replayed batch both ways, the full chain being every step of every
sample, at Δmax 5 and 10: the recipe's ``Run`` on the paper's sizes (256x256, batch 256),
one thread, its buffer filled by the recipe's collector. Repeat by repeat the two
alternate, so that drift on a noisy machine hits both alike. It also records how far the two
agree on that batch (largest absolute difference of the loss terms and of the gradients)
and the mean n. Writes ``benchmarks/results/dcac_chain.json`` and ``.md`` (medians).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import torch
from one_thread import filled_run, parse, write

from torchrl_delay.objectives import DCACLoss

TERMS = ("loss_value", "loss_actor", "loss_alpha")
CHAINS = ("full", "cut at n")


def _full_chain(loss: DCACLoss) -> None:
    """Makes ``loss`` resample every step of every sample (the chain before the cut)."""
    loss.__dict__["_resample"] = lambda td, needed=None: DCACLoss._resample(loss, td)


def _loss_and_backward(loss: DCACLoss, batch, seed: int):
    torch.manual_seed(seed)
    out = loss(batch.clone())
    params = [p for p in loss.parameters() if p.requires_grad]
    grads = torch.autograd.grad(sum(out[t] for t in TERMS), params, allow_unused=True)
    return out, grads


def measure(env: str, max_delay: int, repeats: int, updates: int) -> dict:
    run = filled_run(["algo=dcac", f"delay.high={max_delay}", f"env={env}"],
               Path(f"/tmp/torchrl_delay_dcac_chain/{env}{max_delay}"), 3000)
    loss, batch = run.learner.loss, run.buffer.sample()
    results = {}
    for chain in CHAINS:
        if chain == "full":
            _full_chain(loss)
        results[chain] = _loss_and_backward(loss, batch, seed=0)
        loss.__dict__.pop("_resample", None)
    (full, full_grads), (cut, cut_grads) = results["full"], results["cut at n"]
    times: dict[str, list[float]] = {chain: [] for chain in CHAINS}
    for _ in range(repeats):
        for chain in CHAINS:
            if chain == "full":
                _full_chain(loss)
            start = time.perf_counter()
            for k in range(updates):
                _loss_and_backward(loss, batch, seed=k)
            times[chain].append(1e3 * (time.perf_counter() - start) / updates)
            loss.__dict__.pop("_resample", None)
    medians = {chain: statistics.median(values) for chain, values in times.items()}
    return {
        "env": run.train.env.id, "max_delay": max_delay, "mean_n": float(cut["steps_used"]),
        "ms": times, "median_ms": medians,
        "full / cut": medians["full"] / medians["cut at n"],
        "terms_max_abs_diff": max(float((full[t] - cut[t]).detach().abs()) for t in TERMS),
        "terms_bitwise_equal": all(torch.equal(full[t], cut[t]) for t in TERMS),
        "grads_max_abs_diff": max(float((a - b).abs().max())
                                  for a, b in zip(full_grads, cut_grads, strict=True)
                                  if a is not None),
    }


def main() -> None:
    args = parse(__doc__.split("\n\n")[0], {"repeats": 7, "updates": 10}, env="hopper")
    rows = [measure(args.env, delta, args.repeats, args.updates) for delta in (5, 10)]
    lines = [f"DC/AC's loss and backward pass on one replayed batch ({rows[0]['env']}, "
             "256x256, batch 256, one thread), the resampling chain cut at n against the "
             f"full chain; medians of {args.repeats} interleaved repeats of {args.updates} "
             "(`python benchmarks/dcac_chain.py`).", "",
             "| Δmax | mean n | full chain, ms | cut at n, ms | full / cut | terms: max abs "
             "difference | gradients: max abs difference |", "|---:|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['max_delay']} | {r['mean_n']:.2f} | {r['median_ms']['full']:.1f} | "
              f"{r['median_ms']['cut at n']:.1f} | {r['full / cut']:.2f} | "
              f"{r['terms_max_abs_diff']:.1e} | {r['grads_max_abs_diff']:.1e} |" for r in rows]
    write("dcac_chain", {"repeats": args.repeats, "updates": args.updates}, rows, lines,
          args.context)


if __name__ == "__main__":
    main()
