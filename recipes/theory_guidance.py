"""When is the conservative agent justified? The paper's bounds, and an exact gap.

Prints, for a discount γ, a reward bound R_max and a delay process, the bounds on
J_meta - J*_max (Theorem 3.3's distribution-dependent one, Theorem 3.4's distribution-free one
with its caveat, and the cold-start bound that does hold), then solves a small random MDP
exactly for every constant delay and prints J*_Δ, J_meta and the true gap.

    python recipes/theory_guidance.py --gamma 0.99 --max-delay 5 --process uniform
    python recipes/theory_guidance.py --process poisson --rate 3 --max-delay 10 --states 3
"""

from __future__ import annotations

import argparse

import torch

from torchrl_delay import TruncatedPoissonDelay, UniformDelay
from torchrl_delay.checks import OneLineParser
from torchrl_delay.theory import (
    distribution_bound,
    distribution_free_bound,
    meta_performance,
    optimal_performances,
    random_mdp,
    trivial_bound,
)


def parse_args() -> argparse.Namespace:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--r-max", type=float, default=1.0)
    parser.add_argument("--max-delay", type=int, default=4)
    parser.add_argument("--process", choices=("uniform", "poisson"), default="uniform")
    parser.add_argument("--low", type=int, default=0, help="uniform: smallest delay")
    parser.add_argument("--rate", type=float, default=2.0, help="poisson: the rate μ")
    parser.add_argument("--states", type=int, default=4, help="random MDP: |S|")
    parser.add_argument("--actions", type=int, default=2, help="random MDP: |A|")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    checks = [("--gamma", args.gamma, 0 < args.gamma < 1, "a number in (0, 1)"),
              ("--r-max", args.r_max, args.r_max > 0, "a number > 0"),
              ("--max-delay", args.max_delay, args.max_delay >= 0, "an integer >= 0"),
              ("--low", args.low, 0 <= args.low <= args.max_delay,
               f"an integer in 0..--max-delay ({args.max_delay})"),
              ("--rate", args.rate, args.rate > 0, "a number > 0"),
              ("--states", args.states, args.states >= 1, "an integer >= 1"),
              ("--actions", args.actions, args.actions >= 1, "an integer >= 1"),
              ("--seed", args.seed, args.seed >= 0, "an integer >= 0")]
    for flag, value, ok, allowed in checks:
        if not ok:
            parser.error(f"{flag}: got {value!r}; allowed: {allowed}")
    return args


def main() -> None:
    args = parse_args()
    if args.process == "uniform":
        process = UniformDelay(args.low, args.max_delay)
    else:
        process = TruncatedPoissonDelay(args.rate, args.max_delay)
    print(
        f"{process}: E[Δ] = {process.mean:.3f}, Δmin = {process.min_delay}, "
        f"Δmax = {process.max_delay}; γ = {args.gamma}, R_max = {args.r_max}\n"
    )
    print("Bounds on J_meta - J*_max (the meta-policy's edge over the conservative agent):")
    print(
        f"  Theorem 3.3 (distribution-dependent): "
        f"{distribution_bound(args.gamma, args.r_max, process):12.4f}"
    )
    print(
        f"  Theorem 3.4 (distribution-free):      "
        f"{distribution_free_bound(args.gamma, args.r_max, process.max_delay):12.4f}"
        "   <- not a valid bound in general (tests/test_theory.py)"
    )
    print(
        f"  cold start, E[γ^Δ] R_max / (1 - γ):   "
        f"{trivial_bound(args.gamma, args.r_max, process):12.4f}   (holds)"
    )
    print(f"  scale: R_max / (1 - γ) = {args.r_max / (1 - args.gamma):.4f}\n")

    generator = torch.Generator()
    generator.manual_seed(args.seed)
    mdp = random_mdp(args.states, args.actions, args.gamma, generator, r_max=args.r_max)
    performances = optimal_performances(mdp, process.max_delay)
    meta = meta_performance(performances, process)
    print(
        f"A random MDP (|S| = {args.states}, |A| = {args.actions}, seed {args.seed}, "
        f"max reward {mdp.r_max:.3f}), solved exactly:"
    )
    for delay, value in enumerate(performances.tolist()):
        print(f"  J*_{delay:<2d} = {value:10.4f}   (λ = {float(process.pmf()[delay]):.3f})")
    gap = meta - float(performances[-1])
    print(
        f"  J_meta = {meta:.4f}, J*_max = {float(performances[-1]):.4f}, "
        f"gap = {gap:.4f} ({100 * gap / max(meta, 1e-12):.1f} % of J_meta)"
    )
    print(
        f"  bounds with this MDP's R_max: Theorem 3.3 "
        f"{distribution_bound(args.gamma, mdp.r_max, process):.4f}, Theorem 3.4 "
        f"{distribution_free_bound(args.gamma, mdp.r_max, process.max_delay):.4f}"
    )


if __name__ == "__main__":
    main()
