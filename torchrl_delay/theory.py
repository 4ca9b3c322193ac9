"""The paper's theory as executable functions: its bounds, and exact solutions to check them.

Notation (paper Section 3.3): J*_Δ is the optimal performance of the constant-delay MDP with
delay Δ, J*_max = J*_{Δmax} the conservative agent's, and J_meta = E_λ[J*_Δ] the meta-policy's
(the paper assumes this weighted average). Rewards lie in [0, R_max], γ in (0, 1).

Bounds (functions of γ, R_max and a delay process):

- Theorem 3.3, pairwise: |J*_Δ - J*_Δ'| <= γ^min(Δ,Δ') / (1 - γ) R_max |Δ - Δ'|
  ([`pairwise_bound`][torchrl_delay.theory.pairwise_bound]);
- Theorem 3.3, distribution-dependent: 0 <= J_meta - J*_max
  <= γ^Δmin / (1 - γ) R_max (Δmax - E_λ[Δ])
  ([`distribution_bound`][torchrl_delay.theory.distribution_bound]);
- Theorem 3.4, distribution-free: 0 <= J_meta - J*_max <= R_max / (1 - γ) (1 - γ^Δmax)
  ([`distribution_free_bound`][torchrl_delay.theory.distribution_free_bound]). Its proof subtracts
  an *upper* bound of J*_max as if it were a lower bound, and the statement fails on MDPs where one
  step of delay costs nothing and Δmax steps cost much: see
  [`one_step_memory_mdp`][torchrl_delay.theory.one_step_memory_mdp] and ``tests/test_theory.py``.

Exact solutions ([`optimal_performance`][torchrl_delay.theory.optimal_performance]): for a finite
MDP (P[s, a, s'], R[s, a]) the constant-delay MDP with delay Δ is the augmented MDP on x = (s_{t-Δ},
a_{t-Δ}, ..., a_{t-1}) in S x A^Δ, with reward E[R(s_t, a) | x] under the belief of s_t (paper eqs.
3-5). It is solved by policy iteration with exact linear solves, under the cold-start protocol the
proofs use: zero reward before step Δ, rewards of steps t >= Δ discounted by γ^t, and the warm-up
actions a_0, ..., a_{Δ-1} chosen (open loop, since nothing is observed yet) to maximise the
result. All of it is vectorised: the Δ = 4, |S| = 5, |A| = 3 augmented MDP has 405 states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchrl_delay.delays import DelayProcess, check_non_negative_int

__all__ = [
    "FiniteMDP",
    "distribution_bound",
    "distribution_free_bound",
    "meta_performance",
    "one_step_memory_mdp",
    "optimal_performance",
    "optimal_performances",
    "pairwise_bound",
    "random_mdp",
    "trivial_bound",
]


# ----------------------------------------------------------------------------- arguments
def _check_gamma(gamma: float) -> float:
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 < gamma < 1:
        raise ValueError(
            f"gamma must be a discount factor in the open interval (0, 1); got {gamma!r}"
        )
    return float(gamma)


def _check_r_max(r_max: float) -> float:
    if (
        isinstance(r_max, bool)
        or not isinstance(r_max, (int, float))
        or not math.isfinite(r_max)
        or r_max < 0
    ):
        raise ValueError(f"r_max must be a finite reward bound >= 0; got {r_max!r}")
    return float(r_max)


def _check_process(process: DelayProcess) -> DelayProcess:
    if not isinstance(process, DelayProcess):
        raise ValueError(
            f"process must be a torchrl_delay.delays.DelayProcess; got {type(process).__name__}"
        )
    return process


# ----------------------------------------------------------------------------- bounds
def pairwise_bound(gamma: float, r_max: float, delay_a: int, delay_b: int) -> float:
    """Theorem 3.3: the bound on |J*_Δ - J*_Δ'|."""
    gamma, r_max = _check_gamma(gamma), _check_r_max(r_max)
    delay_a = check_non_negative_int(delay_a, "delay_a")
    delay_b = check_non_negative_int(delay_b, "delay_b")
    return gamma ** min(delay_a, delay_b) / (1 - gamma) * r_max * abs(delay_a - delay_b)


def distribution_bound(gamma: float, r_max: float, process: DelayProcess) -> float:
    """Theorem 3.3: γ^Δmin / (1 - γ) R_max (Δmax - E_λ[Δ]), a bound on J_meta - J*_max."""
    gamma, r_max, process = _check_gamma(gamma), _check_r_max(r_max), _check_process(process)
    return gamma**process.min_delay / (1 - gamma) * r_max * (process.max_delay - process.mean)


def distribution_free_bound(gamma: float, r_max: float, max_delay: int) -> float:
    """Theorem 3.4: R_max / (1 - γ) (1 - γ^Δmax), claimed to bound J_meta - J*_max.

    Not a valid bound in general (see the module docstring); kept as the paper states it.
    """
    gamma, r_max = _check_gamma(gamma), _check_r_max(r_max)
    max_delay = check_non_negative_int(max_delay, "max_delay")
    return r_max / (1 - gamma) * (1 - gamma**max_delay)


def trivial_bound(gamma: float, r_max: float, process: DelayProcess) -> float:
    """A bound that does hold: J*_Δ - J*_max <= J*_Δ <= γ^Δ R_max / (1 - γ) under the cold
    start, so J_meta - J*_max <= E_λ[γ^Δ] R_max / (1 - γ). Ours, not the paper's."""
    gamma, r_max, process = _check_gamma(gamma), _check_r_max(r_max), _check_process(process)
    pmf = process.pmf()
    discount = gamma ** torch.arange(pmf.numel(), dtype=torch.float64)
    return float((pmf * discount).sum()) * r_max / (1 - gamma)


# ----------------------------------------------------------------------------- MDPs
@dataclass
class FiniteMDP:
    """P[s, a, s'] (rows sum to 1), R[s, a] in [0, r_max], initial distribution rho[s]."""

    transition: torch.Tensor
    reward: torch.Tensor
    initial: torch.Tensor
    gamma: float

    def __post_init__(self):
        self.transition = torch.as_tensor(self.transition, dtype=torch.float64)
        self.reward = torch.as_tensor(self.reward, dtype=torch.float64)
        self.initial = torch.as_tensor(self.initial, dtype=torch.float64)
        self.gamma = _check_gamma(self.gamma)
        if self.transition.ndim != 3 or self.transition.shape[0] != self.transition.shape[2]:
            raise ValueError(
                f"transition must have shape (S, A, S); got {tuple(self.transition.shape)}"
            )
        n_states, n_actions, _ = self.transition.shape
        if (self.transition < 0).any() or not torch.allclose(
            self.transition.sum(-1), torch.ones(n_states, n_actions, dtype=torch.float64)
        ):
            raise ValueError("transition rows P[s, a, :] must be >= 0 and sum to 1")
        if self.reward.shape != (n_states, n_actions):
            raise ValueError(
                f"reward must have shape (S, A) = ({n_states}, {n_actions}); "
                f"got {tuple(self.reward.shape)}"
            )
        if (self.reward < 0).any():
            raise ValueError("reward must be >= 0 (the bounds assume rewards in [0, R_max])")
        if self.initial.shape != (n_states,) or not torch.isclose(
            self.initial.sum(), torch.tensor(1.0, dtype=torch.float64)
        ):
            raise ValueError(f"initial must be a distribution over the {n_states} states")

    @property
    def r_max(self) -> float:
        return float(self.reward.max())


def random_mdp(
    n_states: int,
    n_actions: int,
    gamma: float,
    generator: torch.Generator | None = None,
    r_max: float = 1.0,
) -> FiniteMDP:
    """A random finite MDP (Dirichlet(1) transitions, uniform rewards in [0, r_max])."""
    g = generator
    transition = -torch.log(
        torch.rand(n_states, n_actions, n_states, generator=g, dtype=torch.float64)
    )
    transition = transition / transition.sum(-1, keepdim=True)
    reward = r_max * torch.rand(n_states, n_actions, generator=g, dtype=torch.float64)
    initial = -torch.log(torch.rand(n_states, generator=g, dtype=torch.float64))
    return FiniteMDP(transition, reward, initial / initial.sum(), gamma)


def one_step_memory_mdp(gamma: float, r_max: float = 1.0) -> FiniteMDP:
    """A 4-state MDP where one step of delay costs nothing and two cost half the reward.

    The state is s_t = (b_t, b_{t-1}) of fair coin flips b, actions are {0, 1}, and the reward
    is r_max when a_t = b_{t-1}. Delay 0 or 1 reveals b_{t-1}; delay Δ >= 2 does not. By hand,
    under the cold start: J*_0 = r_max / (1 - γ), J*_1 = γ r_max / (1 - γ) and
    J*_Δ = γ^Δ r_max / (2 (1 - γ)) for Δ >= 2.
    """
    transition = torch.zeros(4, 2, 4, dtype=torch.float64)
    reward = torch.zeros(4, 2, dtype=torch.float64)
    for b in range(2):
        for c in range(2):
            s = 2 * b + c
            for new in range(2):
                transition[s, :, 2 * new + b] = 0.5  # (b_t, b_{t-1}) -> (b_{t+1}, b_t)
            reward[s, c] = r_max
    return FiniteMDP(transition, reward, torch.full((4,), 0.25, dtype=torch.float64), gamma)


# ----------------------------------------------------------------------------- exact solver
def _augmented(mdp: FiniteMDP, delay: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Dense augmented transition (X, A, X) and reward (X, A), X = S * A^Δ states.

    x = (s, a_1, ..., a_Δ) is flattened s-major; x' = (s', a_2, ..., a_Δ, a) after action a.
    """
    P, R = mdp.transition, mdp.reward
    n_states, n_actions, _ = P.shape
    # belief of s_t given x: B[s, a_1..a_Δ, s_t] = (P_{a_1} ... P_{a_Δ})[s, s_t]
    belief = torch.eye(n_states, dtype=torch.float64)
    for _ in range(delay):
        belief = torch.einsum("...m,mat->...at", belief, P)
    belief = belief.reshape(n_states * n_actions**delay, n_states)  # (X, S)
    reward = belief @ R  # (X, A): E[R(s_t, a) | x]
    if delay == 0:
        return P.clone(), reward
    rest = n_actions ** (delay - 1)  # (a_2, ..., a_Δ)
    eye_rest = torch.eye(rest, dtype=torch.float64)
    eye_action = torch.eye(n_actions, dtype=torch.float64)
    # P_aug[(s, a_1, r), a, (t, r', c)] = P[s, a_1, t] δ(r, r') δ(a, c)
    dense = torch.einsum("sbt,rq,ac->sbratqc", P, eye_rest, eye_action)
    size = n_states * n_actions**delay
    return dense.reshape(size, n_actions, size), reward


def _policy_iteration(
    transition: torch.Tensor, reward: torch.Tensor, gamma: float, max_iterations: int = 1000
) -> torch.Tensor:
    """Optimal values of a finite MDP, by policy iteration with exact linear solves."""
    n_states = reward.shape[0]
    rows = torch.arange(n_states)
    identity = torch.eye(n_states, dtype=torch.float64)
    policy = reward.argmax(1)
    for _ in range(max_iterations):
        p_policy = transition[rows, policy]  # (X, X)
        values = torch.linalg.solve(identity - gamma * p_policy, reward[rows, policy])
        q = reward + gamma * torch.einsum("xay,y->xa", transition, values)
        best = q.max(1).values
        # Switch only where the gain is real, so that ties cannot make it cycle.
        improve = best > q[rows, policy] + 1e-12 * (1 + best.abs())
        if not improve.any():
            return values
        policy = torch.where(improve, q.argmax(1), policy)
    raise RuntimeError(f"policy iteration did not converge in {max_iterations} iterations")


def optimal_performance(mdp: FiniteMDP, delay: int) -> float:
    """J*_Δ under the cold-start protocol (see the module docstring), exactly."""
    delay = check_non_negative_int(delay, "delay")
    transition, reward = _augmented(mdp, delay)
    values = _policy_iteration(transition, reward, mdp.gamma)
    n_states, n_actions = mdp.reward.shape
    # J*_Δ = γ^Δ max over warm-up actions of E_{s_0 ~ rho}[V*(s_0, a_0, ..., a_{Δ-1})]
    per_warmup = mdp.initial @ values.reshape(n_states, n_actions**delay)
    return float(mdp.gamma**delay * per_warmup.max())


def optimal_performances(mdp: FiniteMDP, max_delay: int) -> torch.Tensor:
    """(J*_0, J*_1, ..., J*_Δmax) as a float64 tensor."""
    max_delay = check_non_negative_int(max_delay, "max_delay")
    return torch.tensor(
        [optimal_performance(mdp, d) for d in range(max_delay + 1)], dtype=torch.float64
    )


def meta_performance(performances: torch.Tensor, process: DelayProcess) -> float:
    """J_meta = E_λ[J*_Δ] for the delay process λ (performances indexed by Δ)."""
    pmf = _check_process(process).pmf()
    if performances.numel() < pmf.numel():
        raise ValueError(
            f"performances must hold J*_0 ... J*_{process.max_delay}; got {performances.numel()}"
        )
    return float((pmf * performances[: pmf.numel()]).sum())
