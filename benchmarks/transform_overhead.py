"""What the delay transforms cost next to an environment step.

Steps per second of HalfCheetah-v5 (one env, and 16 in a ``SerialEnv``), bare versus wrapped
in ``DelayedObservation`` (uniform random delays on {0, ..., Δmax}, the conservative agent with
its default entries), for Δmax in {5, 10, 20}. Variants are interleaved repeat by repeat so
that drift on a noisy machine hits them alike; medians are reported. Two more variants put
the number in context: an identity transform (what any TorchRL transform costs) and the fully
instrumented transform (``info="all"``: every arrival drawn, checked and reported), and the
normal rule (per-environment gathers, mask and age).

The loop is the collector's: ``step_and_maybe_reset`` with pre-drawn random actions.

    python benchmarks/transform_overhead.py            # full run (about 8 minutes here)
    python benchmarks/transform_overhead.py --quick    # a smoke run

Writes benchmarks/results/transform_overhead.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
from torchrl.envs import GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import Transform

from torchrl_delay import DelayedObservation, UniformDelay

RESULTS = Path(__file__).parent / "results"


class Identity(Transform):
    """A transform that does nothing: TorchRL's own cost of wrapping an environment."""


def make_env(n_envs: int, variant: str, max_delay: int):
    def base():
        if n_envs == 1:
            return GymEnv("HalfCheetah-v5")
        return SerialEnv(n_envs, lambda: GymEnv("HalfCheetah-v5"))

    if variant == "bare":
        return base()
    if variant == "identity":
        return TransformedEnv(base(), Identity())
    info = "all" if variant == "instrumented" else None
    rule = "normal" if variant == "normal" else "conservative"
    delay = UniformDelay(0, max_delay)
    return TransformedEnv(base(), DelayedObservation(delay, rule, info=info, seed=0))


def steps_per_second(env, steps: int) -> float:
    td = env.reset()
    actions = env.action_spec.rand((steps,))
    for i in range(min(20, steps)):  # warm-up: caches, lazy allocations
        td["action"] = actions[i]
        _, td = env.step_and_maybe_reset(td)
    start = time.perf_counter()
    for i in range(steps):
        td["action"] = actions[i]
        _, td = env.step_and_maybe_reset(td)
    return steps / (time.perf_counter() - start)


def run(repeats: int, steps_for: dict[int, int], delays: list[int]) -> list[dict]:
    variants = ("bare", "identity", "wrapped", "instrumented", "normal")
    rows = []
    for n_envs, steps in steps_for.items():
        for max_delay in delays:
            envs = {v: make_env(n_envs, v, max_delay) for v in variants}
            samples = {v: [] for v in variants}
            for _ in range(repeats):
                for variant, env in envs.items():
                    samples[variant].append(steps_per_second(env, steps))
            for env in envs.values():
                env.close()
            median = {v: statistics.median(s) for v, s in samples.items()}
            row = {
                "n_envs": n_envs,
                "max_delay": max_delay,
                "bare_steps_per_s": round(median["bare"], 2),
                "wrapped_steps_per_s": round(median["wrapped"], 2),
                "ratio": round(median["bare"] / median["wrapped"], 4),
                "identity_steps_per_s": round(median["identity"], 2),
                "identity_ratio": round(median["bare"] / median["identity"], 4),
                "instrumented_steps_per_s": round(median["instrumented"], 2),
                "instrumented_ratio": round(median["bare"] / median["instrumented"], 4),
                "normal_steps_per_s": round(median["normal"], 2),
                "normal_ratio": round(median["bare"] / median["normal"], 4),
                "overhead_us_per_step": round(1e6 / median["wrapped"] - 1e6 / median["bare"], 1),
                "repeats": repeats,
                "steps_per_repeat": steps,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def markdown(rows: list[dict]) -> str:
    lines = [
        "| envs | Δmax | bare steps/s | wrapped steps/s | ratio bare/wrapped | overhead µs/step "
        "| identity ratio | instrumented ratio | normal-rule ratio |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n_envs']} | {r['max_delay']} | {r['bare_steps_per_s']:.1f} | "
            f"{r['wrapped_steps_per_s']:.1f} | {r['ratio']:.3f} | {r['overhead_us_per_step']:.0f} "
            f"| {r['identity_ratio']:.3f} | {r['instrumented_ratio']:.3f} "
            f"| {r['normal_ratio']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short smoke run")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 16], help="batch sizes")
    parser.add_argument("--name", default="transform_overhead", help="results file name")
    args = parser.parse_args()
    torch.set_num_threads(1)
    threads_requested = torch.get_num_threads()
    if args.quick:
        rows = run(2, {1: 200, 16: 30}, [5])
    else:
        steps = {n: max(30, 4800 // (n + 1)) for n in args.envs}  # ~2 s a repeat
        rows = run(args.repeats, steps, [5, 10, 20])
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {
        "benchmark": "transform_overhead",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
        f"{threads_requested} torch thread requested ({torch.get_num_threads()} reported "
        "after the run: TorchRL's batched envs reset it)",
        "command": "python " + " ".join(["benchmarks/transform_overhead.py", *sys.argv[1:]]),
    }
    name = args.name + ("_quick" if args.quick else "")
    (RESULTS / f"{name}.json").write_text(json.dumps(rows, indent=1) + "\n")
    (RESULTS / f"{name}.md").write_text(
        f"Command: `{meta['command']}` ({meta['machine']}). Medians of {rows[0]['repeats']} "
        "interleaved repeats.\n\n" + markdown(rows)
    )
    print(markdown(rows))


if __name__ == "__main__":
    main()
