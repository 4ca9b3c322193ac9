"""How much BPQL's code's 1e-6 in the tanh correction would change log π, on a trained policy.

``python benchmarks/log_prob_epsilon.py RUN_DIR [--steps 2000]``

BPQL's code computes log π(a | x) with log(1 - tanh(u)² + 1e-6) where we (and TorchRL's
TanhNormal) use the exact log(1 - tanh(u)²) = 2 (log 2 - u - softplus(-2u)). The two differ
only where |u| is large. This rolls the run's policy out stochastically in its own delayed
env and reports, over its samples, the per-sample difference of the summed corrections.
"""

from __future__ import annotations

import argparse
import math

import torch
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_delay.training.evaluation import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="a finished run folder (with policy.pt)")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps: got {args.steps}; allowed: an integer >= 1")
    _, env, policy = load_policy(args.run_dir)
    head = getattr(policy, "_head", None)
    if head is None:
        parser.error("run_dir: its policy is not a tanh-Gaussian actor (FastTanhActor)")
    torch.manual_seed(0)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        rollout = env.rollout(args.steps, policy, break_when_any_done=False)
        loc, scale = head.params_module(rollout[policy.in_keys[0]])
        u = loc + scale * torch.randn_like(loc)
        exact = 2 * (math.log(2.0) - u - torch.nn.functional.softplus(-2 * u))
        with_eps = torch.log(1 - torch.tanh(u).pow(2) + 1e-6)
        change = (with_eps - exact).sum(-1).abs()
    print(f"{args.steps} samples: |u| > 6 in {(u.abs() > 6).float().mean():.4%} of action "
          f"dimensions; |Δ log π| median {change.median():.2e}, 99th percentile "
          f"{change.quantile(0.99):.2e}, max {change.max():.2e} nats")


if __name__ == "__main__":
    main()
