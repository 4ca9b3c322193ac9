"""Demo: a conservative agent on HalfCheetah-v5 under uniform random observation delays.

Rolls out two agents on the same random delays (same seed): the conservative agent, which
uses every state exactly Δmax steps after it was generated, and the normal agent, which uses
states in generation order as soon as they can be used. Prints a timeline of which states were
generated, which arrived (out of order, several at a step) and which each agent used, then
the check of Proposition 3.1: the conservative agent's inputs equal those under a constant
delay Δmax, bit for bit.

    python recipes/demo_timeline.py [--max-delay 5] [--steps 20] [--seed 0]
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import GymEnv, TransformedEnv

from torchrl_delay import (
    DelayedObservation,
    UniformDelay,
    check_policy_keys,
    constant_delay_agent,
)
from torchrl_delay.checks import OneLineParser


def parse_args() -> argparse.Namespace:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-delay", type=int, default=5, help="Δmax, in steps")
    parser.add_argument("--steps", type=int, default=20, help="steps to roll out")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for flag, value, low in (("--max-delay", args.max_delay, 0), ("--steps", args.steps, 1),
                             ("--seed", args.seed, 0)):
        if value < low:
            parser.error(f"{flag}: got {value}; allowed: an integer >= {low}")
    return args


def rollout(transform: DelayedObservation, policy, steps: int, seed: int):
    env = TransformedEnv(GymEnv("HalfCheetah-v5"), transform)
    check_policy_keys(policy, env)
    env.set_seed(seed)
    with torch.no_grad():
        return env.rollout(steps, policy)


def main() -> None:
    args = parse_args()
    torch.manual_seed(args.seed)
    delta = args.max_delay
    delays = UniformDelay(0, delta)
    # A fixed random linear policy of the augmented state x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}).
    layer = torch.nn.Linear(17 + 6 * delta, 6, dtype=torch.float64)
    conservative_policy = TensorDictModule(
        lambda x: torch.tanh(layer(x)).float(), in_keys=["augmented_state"], out_keys=["action"]
    )
    conservative = rollout(
        DelayedObservation(delays, "conservative", info="all", seed=args.seed),
        conservative_policy,
        args.steps,
        args.seed,
    )
    normal = rollout(
        DelayedObservation(delays, "normal", info="all", seed=args.seed),
        TensorDictModule(
            lambda s: torch.tanh(s[..., :6]).float(), in_keys=["observation"], out_keys=["action"]
        ),
        args.steps,
        args.seed,
    )
    drawn = conservative["delay_drawn"][:, 0].tolist()
    arrivals = defaultdict(list)
    for n, d in enumerate(drawn):
        arrivals[n + d].append(n)

    def used(rollout_, t):
        u = int(rollout_["delay_used_step"][t, 0])
        return "-" if u < 0 else f"s_{u}"

    print(f"HalfCheetah-v5, delays uniform on {{0, ..., {delta}}}, seed {args.seed}\n")
    print(f"{'t':>3}  {'generated':<16}{'arrived at t':<22}{'conservative uses':<19}normal uses")
    for t in range(args.steps):
        generated = f"s_{t} (d={drawn[t]}, @{t + drawn[t]})"
        arrived = ", ".join(f"s_{n}" for n in sorted(arrivals.get(t, []))) or "-"
        print(
            f"{t:>3}  {generated:<16}{arrived:<22}{used(conservative, t):<19}"
            f"{used(normal, t)} (age {int(normal['state_age'][t, 0])})"
        )
    warmup = int(conservative["delay_warmup"].sum())
    print(
        f"\nThe conservative agent waited {warmup} warm-up steps (no-op actions), then used "
        f"s_{{t-{delta}}} at every step; the normal agent's age varied in "
        f"{sorted(set(normal['state_age'][:, 0].tolist()))}."
    )

    constant = rollout(constant_delay_agent(delta), conservative_policy, args.steps, args.seed)
    same = all(
        torch.equal(conservative[k], constant[k])
        for k in ("observation", "action_history", "augmented_state", "action")
    )
    print(
        f"Proposition 3.1: inputs under random delays == inputs under constant delay {delta}: "
        f"{'bitwise identical' if same else 'DIFFERENT'}"
    )
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
