"""Bytes per stored transition: what the delay transform's outputs add to a replay buffer.

Rolls out HalfCheetah-v5 (17-d states) and Humanoid-v5 (348-d) under the conservative agent
for Δmax in {5, 20} and counts the bytes of one stored transition (root + "next"), as a
TorchRL collector would hand it to a replay buffer, against the bare environment's. The last
column is what a queue kept *in* the tensordict (Δ + 1 states, root and next) would add
instead, the alternative ``docs/design.md`` weighs (state on the module).

    python benchmarks/stored_bytes.py

Writes benchmarks/results/stored_bytes.json and .md.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torchrl.envs import GymEnv, TransformedEnv

from torchrl_delay import UniformDelay, conservative_agent

RESULTS = Path(__file__).parent / "results"


def bytes_per_transition(env, steps: int = 8) -> int:
    rollout = env.rollout(steps)
    total = sum(
        value.numel() * value.element_size()
        for value in rollout.values(include_nested=True, leaves_only=True)
    )
    return total // steps


def main() -> None:
    torch.manual_seed(0)
    rows = []
    for task in ("HalfCheetah-v5", "Humanoid-v5"):
        bare = bytes_per_transition(GymEnv(task))
        state_bytes = GymEnv(task).observation_spec["observation"].zero().nbytes
        for max_delay in (5, 20):
            env = TransformedEnv(GymEnv(task), conservative_agent(UniformDelay(0, max_delay)))
            wrapped = bytes_per_transition(env)
            rows.append(
                {
                    "task": task,
                    "max_delay": max_delay,
                    "bare_bytes": bare,
                    "wrapped_bytes": wrapped,
                    "ratio": round(wrapped / bare, 2),
                    "queue_in_tensordict_extra_bytes": 2 * (max_delay + 1) * state_bytes,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "stored_bytes.json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = [
        "Command: `python benchmarks/stored_bytes.py`. Bytes of one stored transition (root and "
        "next).\n",
        "| task | Δmax | bare | with the conservative transform | ratio | a queue in the "
        "tensordict would add |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['max_delay']} | {r['bare_bytes']} | {r['wrapped_bytes']} | "
            f"{r['ratio']} | {r['queue_in_tensordict_extra_bytes']} |"
        )
    (RESULTS / "stored_bytes.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
