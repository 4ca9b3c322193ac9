"""Do two MuJoCo releases step the tasks alike? A fixed action sequence, states compared.

``python benchmarks/mujoco_dynamics.py --other-python /path/to/venv/bin/python``

Runs each task for ``--steps`` steps from ``reset(seed=0)`` under actions drawn from one
seeded NumPy generator, here and under the other interpreter (a virtual environment with
another ``mujoco`` release, ``gymnasium``, and the ``imageio`` and ``packaging`` its MuJoCo
tasks import), and writes the largest absolute difference of the observations and of the
rewards per task to ``benchmarks/results/mujoco_dynamics.{json,md}``, with the first step
that differs and by how much. Identical dynamics give 0.0 everywhere; a model that steps
alike but rounds differently differs by about 1e-15 at first, and a chaotic task (a
running HalfCheetah) amplifies that over the steps.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

TASKS = ("HalfCheetah-v5", "InvertedPendulum-v5", "Hopper-v5", "Walker2d-v5")
RESULTS = Path(__file__).resolve().parent / "results"


def rollout(task: str, steps: int) -> dict:
    """Observations and rewards of ``steps`` steps under seeded uniform actions (episodes
    restart with the next seed when they end)."""
    import gymnasium as gym
    import mujoco
    import numpy as np

    env = gym.make(task)
    actions = np.random.default_rng(0).uniform(env.action_space.low, env.action_space.high,
                                               size=(steps, *env.action_space.shape))
    observation, _ = env.reset(seed=0)
    observations, rewards, episode = [observation.tolist()], [], 0
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(observation.tolist())
        rewards.append(float(reward))
        if terminated or truncated:
            episode += 1
            observation, _ = env.reset(seed=episode)
    return {"mujoco": mujoco.__version__, "gymnasium": gym.__version__,
            "observations": observations, "rewards": rewards}


def compare(here: dict, other: dict) -> dict:
    import numpy as np

    obs = np.abs(np.array(here["observations"]) - np.array(other["observations"]))
    rew = np.abs(np.array(here["rewards"]) - np.array(other["rewards"]))
    first = np.nonzero(obs.max(-1) > 0)[0]
    return {"max_obs_diff": float(obs.max()), "max_reward_diff": float(rew.max()),
            "first_differing_step": int(first[0]) if len(first) else None,
            "first_step_obs_diff": float(obs[first[0]].max()) if len(first) else 0.0,
            "obs_diff_at_10": float(obs[:11].max())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--other-python", type=Path, help="the interpreter of the other release")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--dump", help=argparse.SUPPRESS)  # a task's rollout as JSON, on stdout
    args = parser.parse_args()
    if args.dump:
        print(json.dumps(rollout(args.dump, args.steps)))
        return 0
    if args.other_python is None or not args.other_python.exists():
        parser.error("--other-python: the python of a venv with the other mujoco release")
    rows = []
    for task in TASKS:
        here = rollout(task, args.steps)
        out = subprocess.run([str(args.other_python), __file__, "--dump", task, "--steps",
                              str(args.steps)], capture_output=True, text=True, check=True)
        other = json.loads(out.stdout)
        rows.append({"task": task, "steps": args.steps, "mujoco": here["mujoco"],
                     "other_mujoco": other["mujoco"], "gymnasium": here["gymnasium"],
                     "other_gymnasium": other["gymnasium"], **compare(here, other)})
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "mujoco_dynamics.json").write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    lines = ["Two MuJoCo releases on one fixed action sequence (`benchmarks/mujoco_dynamics.py`)",
             "", "| task | steps | MuJoCo (gymnasium) | against | max obs diff | max reward diff |"
             " first differing step | its obs diff | max obs diff, steps 0-10 |",
             "|---|---:|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['steps']} | {r['mujoco']} ({r['gymnasium']}) | "
                     f"{r['other_mujoco']} ({r['other_gymnasium']}) | {r['max_obs_diff']:.3g} | "
                     f"{r['max_reward_diff']:.3g} | {r['first_differing_step']} | "
                     f"{r['first_step_obs_diff']:.3g} | {r['obs_diff_at_10']:.3g} |")
    (RESULTS / "mujoco_dynamics.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
