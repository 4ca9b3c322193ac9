"""Does this checkout train what an older commit trained? Bit for bit, on short runs.

``python benchmarks/same_training.py --commit REV [--algos A B ...] [--frames 2000]
[KEY=VALUE ...]``

Result files made at an older commit stand for today's code only where today's code trains
the same thing. For each agent, this trains one short run of ``recipes/train.py`` (by default
the falls suite's Walker2d-v5 cell at Δmax 10, two stacked seeds, ``init_random_frames``
1000, so that 1000 updates run) twice, side by side: in a git worktree of ``REV`` and in this
checkout. It then compares the two runs' final checkpoints: every tensor of the loss
(parameters, target parameters, temperature), the optimiser's state, the replay buffer and
the random-number states, and every evaluation return. Writes
``benchmarks/results/same_training.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: checkpoint entries that say where and when a run was made, not what it trained (and every
#: leaf named wall_clock, such as each evaluation's)
NOT_TRAINED = {"config", "code_history", "wall_clock"}
RUN = ["experiment=bench_falls", "env=walker2d", "delay.high=10", "seeds=[0,1]",
       "init_random_frames=1000", "eval_every=1000", "checkpoint_every=1000",
       "eval_episodes=2"]


def leaves(value: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """Every leaf of a checkpoint (tensors, numbers, strings) with its path."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from leaves(item, f"{path}/{key}")
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            yield from leaves(item, f"{path}/{index}")
    else:
        yield path, value


def compare(old: dict, new: dict) -> dict[str, Any]:
    """Leaf by leaf: how many are bitwise equal, which differ, which only one side holds."""
    def trained(checkpoint: dict) -> dict[str, Any]:
        return {path: value for path, value in leaves(
            {k: v for k, v in checkpoint.items() if k not in NOT_TRAINED})
            if not path.endswith("/wall_clock")}

    old_leaves, new_leaves = trained(old), trained(new)
    differ, largest = [], 0.0
    for path in sorted(old_leaves.keys() & new_leaves.keys()):
        a, b = old_leaves[path], new_leaves[path]
        if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
            same = a.shape == b.shape and a.dtype == b.dtype and torch.equal(a, b)
            if not same and a.shape == b.shape and a.is_floating_point():
                largest = max(largest, (a.double() - b.double()).abs().max().item())
        else:
            same = a == b
        if not same:
            differ.append(path)
    tensors = sum(isinstance(v, torch.Tensor) for v in old_leaves.values())
    return {"leaves": len(old_leaves), "tensors": tensors, "differ": differ,
            "largest_difference": largest,
            "only_old": sorted(old_leaves.keys() - new_leaves.keys()),
            "only_new": sorted(new_leaves.keys() - old_leaves.keys())}


def train(checkout: Path, runs_root: Path, algo: str, frames: int,
          overrides: list[str]) -> subprocess.Popen:
    args = [sys.executable, str(checkout / "recipes" / "train.py"), *RUN, f"algo={algo}",
            f"total_frames={frames}", f"runs_root={runs_root}", "progress=false",
            "logger=none", *overrides]
    return subprocess.Popen(args, cwd=checkout, env={**os.environ, "PYTHONPATH": str(checkout)},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finished(process: subprocess.Popen, what: str) -> None:
    output, _ = process.communicate()
    if process.returncode != 0:
        sys.exit(f"{what}: the run failed ({process.returncode}):\n{output[-2000:]}")


def run_folders(runs_root: Path) -> dict[str, Path]:
    return {path.parent.relative_to(runs_root).as_posix(): path.parent
            for path in sorted(runs_root.rglob("checkpoint.pt"))}


def measure(commit: str, algos: list[str], frames: int, overrides: list[str],
            scratch: Path) -> list[dict[str, Any]]:
    worktree = scratch / "worktree"
    subprocess.run(["git", "worktree", "add", "--detach", str(worktree), commit], cwd=ROOT,
                   check=True, capture_output=True)
    try:
        rows = []
        for algo in algos:
            old_root, new_root = scratch / algo / "old", scratch / algo / "new"
            runs = [train(worktree, old_root, algo, frames, overrides),
                    train(ROOT, new_root, algo, frames, overrides)]
            finished(runs[0], f"--commit {commit}")
            finished(runs[1], "this checkout")
            old_runs, new_runs = run_folders(old_root), run_folders(new_root)
            if sorted(old_runs) != sorted(new_runs):
                sys.exit(f"{algo}: the two commits made different run folders: "
                         f"{sorted(old_runs)} against {sorted(new_runs)}")
            for name in old_runs:
                load = {"weights_only": False, "map_location": "cpu"}
                old_state = torch.load(old_runs[name] / "checkpoint.pt", **load)
                row = compare(old_state, torch.load(new_runs[name] / "checkpoint.pt", **load))
                returns = [[(e["frames"], e["returns"]) for e in json.loads(
                    (runs[name] / "evaluations.json").read_text())]
                    for runs in (old_runs, new_runs)]
                rows.append({"algo": algo, "run": name, "updates": old_state["updates"], **row,
                             "same_evaluations": returns[0] == returns[1]})
        return rows
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=ROOT,
                       check=False, capture_output=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--commit", required=True, help="the older commit (any git revision)")
    parser.add_argument("--algos", nargs="+",
                        default=["conservative_bpql", "conservative_sac", "normal_sac"])
    parser.add_argument("--frames", type=int, default=2000,
                        help="total_frames of each run (updates start at 1000)")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="more train overrides for both runs")
    args = parser.parse_args()
    if args.frames <= 1000:
        parser.error(f"--frames: got {args.frames}; allowed: an integer > 1000 (updates "
                     "start after 1000 random-action frames)")
    found = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{args.commit}^{{commit}}"],
                           cwd=ROOT, capture_output=True, text=True)
    if found.returncode != 0:
        parser.error(f"--commit: got {args.commit!r}; allowed: a commit of this repository's "
                     "history (a shallow clone may lack it: git fetch --unshallow)")
    commit = found.stdout.strip()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="same_training_") as scratch:
        rows = measure(commit, args.algos, args.frames, args.overrides, Path(scratch))
    meta = {"benchmark": "same_training", "commit": commit, "checkout": head,
            "frames": args.frames, "run": [*RUN, *args.overrides],
            "torch": torch.__version__, "machine": platform.processor() or platform.machine()}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "same_training.json").write_text(json.dumps({"meta": meta, "rows": rows},
                                                          indent=1) + "\n")
    lines = table(meta, rows)
    (RESULTS / "same_training.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def grouped(paths: list[str]) -> str:
    """Checkpoint paths with their list indices as ``*``, each with its count."""
    counts: dict[str, int] = {}
    for path in paths:
        key = "/".join("*" if part.isdigit() else part for part in path.split("/"))
        counts[key] = counts.get(key, 0) + 1
    return ", ".join(f"`{key}` ({n})" for key, n in counts.items()) or "none"


def table(meta: dict[str, Any], rows: list[dict[str, Any]]) -> list[str]:
    commit, head = meta["commit"][:12], meta["checkout"][:12]
    lines = [f"Training of {commit} (--commit) against this checkout ({head}, with its "
             f"uncommitted changes): {' '.join(meta['run'])}, {meta['frames']} frames, side by "
             "side; the final checkpoints compared leaf by leaf "
             "(`python benchmarks/same_training.py`).", "",
             "| agent | run | updates | checkpoint leaves | tensors | bitwise equal | largest "
             "difference | evaluation returns equal |", "|---|---|---:|---:|---:|---:|---:|---|"]
    lines += [f"| {r['algo']} | {r['run']} | {r['updates']} | {r['leaves']} | {r['tensors']} | "
              f"{r['leaves'] - len(r['differ'])} | {r['largest_difference']:.3g} | "
              f"{'yes' if r['same_evaluations'] else 'no'} |" for r in rows]
    notes = sorted({f"- only at {commit}: {grouped(r['only_old'])}; only here: "
                    f"{grouped(r['only_new'])}; differ: {grouped(r['differ'])}" for r in rows
                    if r["differ"] or r["only_old"] or r["only_new"]})
    return [*lines, "", "Leaves that are not in both, or differ (list indices as *):", *notes
            ] if notes else lines


if __name__ == "__main__":
    main()
