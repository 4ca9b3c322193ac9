"""Searches random small MDPs for violations of Theorem 3.4, with delays on the paper's
support {1, ..., Δmax}; seeded, so that its counts are reproduced by running it again.

``python benchmarks/theorem_3_4_search.py [--mdps 300] [--seed 0] [--max-delay 2]``

Each draw: |S| in {2, 3}, |A| = 2, γ uniform on (0.01, 0.99), a random MDP
(``theory.random_mdp``) and a random pmf on {1, ..., Δmax} (zero mass on Δ = 0). It checks
J_meta - J*_Δmax <= R_max (1 - γ^Δmax) / (1 - γ), Theorem 3.4's distribution-free bound,
with the exact solver (``theory.optimal_performances``, ``theory.meta_performance``).
Writes ``benchmarks/results/theorem_3_4_search.json`` and ``.md``: the count, and each
violation's draw index, sizes, γ, pmf, gap and bound, enough to rebuild it
(:func:`draw`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from torchrl_delay.delays import EmpiricalDelay
from torchrl_delay.theory import (
    FiniteMDP,
    distribution_free_bound,
    meta_performance,
    optimal_performances,
    random_mdp,
)

RESULTS = Path(__file__).parent / "results"
TOLERANCE = 1e-9


def draw(generator: torch.Generator, max_delay: int) -> tuple[FiniteMDP, EmpiricalDelay]:
    """One random MDP and one delay pmf on {1, ..., max_delay}, from ``generator``."""
    states = int(torch.randint(2, 4, (1,), generator=generator))
    gamma = float(torch.rand(1, generator=generator)) * 0.98 + 0.01
    mdp = random_mdp(states, 2, gamma, generator)
    weights = torch.rand(max_delay, generator=generator, dtype=torch.float64)
    pmf = torch.cat([torch.zeros(1, dtype=torch.float64), weights / weights.sum()])
    return mdp, EmpiricalDelay(pmf)


def gap_and_bound(mdp: FiniteMDP, process: EmpiricalDelay) -> tuple[float, float]:
    performances = optimal_performances(mdp, process.max_delay)
    gap = meta_performance(performances, process) - float(performances[process.max_delay])
    return gap, distribution_free_bound(mdp.gamma, mdp.r_max, process.max_delay)


def search(mdps: int, seed: int, max_delay: int) -> dict:
    generator = torch.Generator()
    generator.manual_seed(seed)
    violations = []
    for index in range(mdps):
        mdp, process = draw(generator, max_delay)
        gap, bound = gap_and_bound(mdp, process)
        if gap > bound + TOLERANCE:
            violations.append({"draw": index, "states": mdp.reward.shape[0],
                               "gamma": mdp.gamma, "pmf": process.pmf().tolist(),
                               "r_max": mdp.r_max, "gap": gap, "bound": bound})
    return {"mdps": mdps, "seed": seed, "max_delay": max_delay, "actions": 2,
            "violations": violations}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mdps", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-delay", type=int, default=2)
    args = parser.parse_args()
    if args.mdps < 1:
        parser.error(f"--mdps: got {args.mdps}; allowed: an integer >= 1")
    if args.max_delay < 2:
        parser.error(f"--max-delay: got {args.max_delay}; allowed: an integer >= 2 (with "
                     "Δmax = 1 the support {1} is a constant delay and the gap is 0)")
    result = search(args.mdps, args.seed, args.max_delay)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "theorem_3_4_search.json").write_text(json.dumps(result, indent=2) + "\n")
    found = result["violations"]
    lines = [f"# Theorem 3.4 on random MDPs, delays on {{1, ..., {args.max_delay}}}", "",
             f"`python benchmarks/theorem_3_4_search.py --mdps {args.mdps} --seed {args.seed} "
             f"--max-delay {args.max_delay}`: {len(found)} of {args.mdps} random MDPs "
             "(|S| in {2, 3}, |A| = 2) break the bound.", ""]
    if found:
        lines += ["| draw | |S| | γ | pmf on {0, ..., Δmax} | J_meta - J*_max | bound |",
                  "|---:|---:|---:|---|---:|---:|",
                  *[f"| {v['draw']} | {v['states']} | {v['gamma']:.3f} | "
                    f"{', '.join(f'{p:.3f}' for p in v['pmf'])} | {v['gap']:.4f} | "
                    f"{v['bound']:.4f} |" for v in found[:20]], ""]
    (RESULTS / "theorem_3_4_search.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
