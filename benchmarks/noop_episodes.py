"""How long an episode lasts under the zero action: what the delay warm-up's no-ops leave
the agent (each episode's first Δmax steps are no-ops, before x_t exists).

    python benchmarks/noop_episodes.py [--episodes 200] [ENV_ID ...]

Seeds 0..episodes-1, at most 1000 steps an episode. Writes benchmarks/results/
noop_episodes.json ({env id: [lengths]}), which the learning report reads instead of
simulating.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

RESULT = Path(__file__).parent / "results" / "noop_episodes.json"
DEFAULT_ENVS = ["InvertedPendulum-v5", "HalfCheetah-v5", "Hopper-v5", "Walker2d-v5"]


def noop_episode_lengths(env_id: str, episodes: int = 200, limit: int = 1000) -> list[int]:
    """Episode lengths under the zero action, seeds 0..episodes-1."""
    env = gym.make(env_id)
    lengths = []
    for seed in range(episodes):
        env.reset(seed=seed)
        zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
        steps, ended = 0, False
        while not ended and steps < limit:
            _, _, terminated, truncated, _ = env.step(zero)
            steps, ended = steps + 1, terminated or truncated
        lengths.append(steps)
    env.close()
    return lengths


def main(argv: list[str] | None = None) -> dict[str, list[int]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("envs", nargs="*", default=DEFAULT_ENVS)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes: got {args.episodes}; allowed: an integer >= 1")
    result = {env_id: noop_episode_lengths(env_id, args.episodes) for env_id in args.envs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result) + "\n")
    return result


if __name__ == "__main__":
    main()
