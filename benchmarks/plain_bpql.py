"""A plain-PyTorch conservative-BPQL loop: the baseline of ``train_throughput.py``.

Hand-written tensors only (no TensorDict, no TorchRL): a gymnasium env, the conservative
agent's view as a ring of the last Δ+1 true states and Δ actions (by Proposition 3.1 the
conservative agent under any delay process with maximum Δ sees exactly this), a flat
tensor replay buffer, and the SAC update of BPQL (actor on x_t, twin beta critic on s_t).
It is written the way a researcher would write it by hand, to measure what the library's
abstractions cost. It is not used by the library.
"""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F


def mlp(inputs: int, outputs: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(inputs, width), nn.ReLU()]
        inputs = width
    layers.append(nn.Linear(inputs, outputs))
    return nn.Sequential(*layers)


class PlainBPQL:
    """BPQL's update: the actor reads x_t, the twin beta critic reads (s_t, a_t)."""

    def __init__(
        self,
        augmented_dim: int,
        state_dim: int,
        action_dim: int,
        hidden: tuple[int, ...] = (256, 256),
        lr: float = 3e-4,
        gamma: float = 0.99,
        tau: float = 0.005,
        alpha_init: float = 0.2,
        fused_adam: bool = False,
    ) -> None:
        self.actor = mlp(augmented_dim, 2 * action_dim, hidden)
        self.critics = nn.ModuleList(mlp(state_dim + action_dim, 1, hidden) for _ in range(2))
        self.target_critics = nn.ModuleList(
            mlp(state_dim + action_dim, 1, hidden) for _ in range(2)
        )
        self.target_critics.load_state_dict(self.critics.state_dict())
        self.target_critics.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(alpha_init), requires_grad=True)
        self.target_entropy = -float(action_dim)
        adam = {"lr": lr, "fused": True} if fused_adam else {"lr": lr}
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), **adam)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), **adam)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], **adam)
        self.gamma, self.tau = gamma, tau

    def sample(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.actor(x).chunk(2, -1)
        std = log_std.clamp(-20, 2).exp()
        u = mean + std * torch.randn_like(mean)
        action = torch.tanh(u)
        z = (u - mean) / std
        log_prob = (-0.5 * z**2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return action, log_prob

    def update(self, batch: dict[str, torch.Tensor]) -> None:
        x, s, a, r = batch["x"], batch["s"], batch["a"], batch["r"]
        x2, s2, term = batch["x2"], batch["s2"], batch["term"]
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            a2, logp2 = self.sample(x2)
            sa2 = torch.cat([s2, a2], -1)
            q2 = torch.min(self.target_critics[0](sa2), self.target_critics[1](sa2)).squeeze(-1)
            target = r + self.gamma * (1 - term) * (q2 - alpha * logp2)
        sa = torch.cat([s, a], -1)
        critic_loss = sum(F.mse_loss(q(sa).squeeze(-1), target) for q in self.critics)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        new_a, logp = self.sample(x)
        sa_new = torch.cat([s, new_a], -1)
        self.critics.requires_grad_(False)
        q_new = torch.min(self.critics[0](sa_new), self.critics[1](sa_new)).squeeze(-1)
        self.critics.requires_grad_(True)
        actor_loss = (alpha * logp - q_new).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()

        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            for p, tp in zip(
                self.critics.parameters(), self.target_critics.parameters(), strict=True
            ):
                tp.lerp_(p, self.tau)


class PlainBuffer:
    """A flat tensor ring buffer of BPQL tuples."""

    def __init__(self, capacity: int, dims: dict[str, int]) -> None:
        self.data = {k: torch.zeros(capacity, *([d] if d else [])) for k, d in dims.items()}
        self.capacity, self.size, self.cursor = capacity, 0, 0

    def add(self, **row: torch.Tensor) -> None:
        for k, v in row.items():
            self.data[k][self.cursor] = v
        self.cursor = (self.cursor + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        idx = torch.randint(self.size, (batch_size,))
        return {k: v[idx] for k, v in self.data.items()}


def run_plain(
    env_id: str = "HalfCheetah-v5",
    delay: int = 5,
    steps: int = 2000,
    warmup: int = 256,
    batch_size: int = 256,
    hidden: tuple[int, ...] = (256, 256),
    seed: int = 0,
    update: bool = True,
    act: bool = True,
    threads: int | None = None,
    fused_adam: bool = False,
) -> float:
    """Runs ``warmup + steps`` env steps; returns steps per second over the last ``steps``.

    The first ``warmup`` steps act at random and do not update (they fill the buffer);
    each later step acts with the policy and makes one update.

    The conservative agent's x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}) is read from a ring of
    true states; during the first Δ steps of an episode it takes no-op actions and no tuple
    is stored (as BPQL's code). A tuple (x_k, s_k, a_k, r_k, x_{k+1}, s_{k+1}) becomes
    storable once s_{k+1} is used, Δ steps later; at an episode end the pending ones go in.
    """
    if threads is not None:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    env = gym.make(env_id)
    state_dim = env.observation_space.shape[0]
    action_dim = env.action_space.shape[0]
    aug_dim = state_dim + delay * action_dim
    agent = PlainBPQL(aug_dim, state_dim, action_dim, hidden, fused_adam=fused_adam)
    buffer = PlainBuffer(
        warmup + steps + 1,
        {"x": aug_dim, "s": state_dim, "a": action_dim, "r": 0, "x2": aug_dim, "s2": state_dim,
         "term": 0},
    )
    obs, _ = env.reset(seed=seed)
    states = [torch.as_tensor(obs, dtype=torch.float32)]
    actions: list[torch.Tensor] = []
    augmented: list[torch.Tensor | None] = []
    pending: list[tuple] = []
    t = 0
    start = time.perf_counter()
    for step in range(warmup + steps):
        if step == warmup:
            start = time.perf_counter()
        if t >= delay and step < warmup:
            x = torch.cat([states[t - delay], *actions[t - delay : t]])
            action = torch.rand(action_dim) * 2 - 1
        elif t >= delay:
            x = torch.cat([states[t - delay], *actions[t - delay : t]])
            if act:
                with torch.no_grad():
                    action = agent.sample(x.unsqueeze(0))[0].squeeze(0)
            else:
                action = torch.zeros(action_dim)
        else:
            x = None
            action = torch.zeros(action_dim)
        obs, reward, terminated, truncated, _ = env.step(action.numpy().astype(np.float64))
        states.append(torch.as_tensor(obs, dtype=torch.float32))
        actions.append(action)
        augmented.append(x)
        t += 1
        if t - 1 >= delay:
            pending.append((t - 1, float(reward), float(terminated)))
        if terminated or truncated:
            # the last x_{t} is needed as x_{k+1} of the last tuple
            x_last = torch.cat([states[t - delay], *actions[t - delay : t]])
            augmented.append(x_last)
            release, pending = pending, []
        else:
            release = [p for p in pending if p[0] + 1 + delay <= t]
            pending = pending[len(release) :]
        for k, r, term in release:
            x_next = augmented[k + 1] if k + 1 < len(augmented) else None
            if x_next is None:
                x_next = torch.cat([states[k + 1 - delay], *actions[k + 1 - delay : k + 1]])
            buffer.add(x=augmented[k], s=states[k], a=actions[k], r=torch.tensor(r),
                       x2=x_next, s2=states[k + 1], term=torch.tensor(term))
        if terminated or truncated:
            obs, _ = env.reset()
            states = [torch.as_tensor(obs, dtype=torch.float32)]
            actions, augmented, t = [], [], 0
        if update and step >= warmup and buffer.size >= batch_size:
            agent.update(buffer.sample(batch_size))
    return steps / (time.perf_counter() - start)


def plain_update_rate(
    augmented_dim: int, state_dim: int, action_dim: int, updates: int, batch_size: int = 256,
    hidden: tuple[int, ...] = (256, 256), threads: int | None = None,
) -> float:
    """Updates per second of :class:`PlainBPQL` alone, on one fixed random batch."""
    if threads is not None:
        torch.set_num_threads(threads)
    agent = PlainBPQL(augmented_dim, state_dim, action_dim, hidden)
    batch = {"x": torch.randn(batch_size, augmented_dim), "s": torch.randn(batch_size, state_dim),
             "a": torch.rand(batch_size, action_dim) * 2 - 1, "r": torch.randn(batch_size),
             "x2": torch.randn(batch_size, augmented_dim),
             "s2": torch.randn(batch_size, state_dim), "term": torch.zeros(batch_size)}
    for _ in range(10):
        agent.update(batch)
    start = time.perf_counter()
    for _ in range(updates):
        agent.update(batch)
    return updates / (time.perf_counter() - start)
