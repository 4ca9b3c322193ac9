"""Shared helpers: a per-environment table of delays and a rollout with a known policy."""

from __future__ import annotations

import os
from dataclasses import dataclass

import pytest
import torch
from hypothesis import settings
from hypothesis import strategies as st
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from torchrl_delay.delays import DelayProcess
from torchrl_delay.testing import StepIndexEnv

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(1)

# The default run is deterministic (the same examples on every machine, so CI cannot turn red
# by luck); HYPOTHESIS_PROFILE=explore draws new examples, and HYPOTHESIS_SCALE=10 draws ten
# times as many: run both now and then to search for what the fixed examples miss.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def examples(count: int) -> int:
    """A property test's example budget, scaled by HYPOTHESIS_SCALE (default 1)."""
    return count * int(os.environ.get("HYPOTHESIS_SCALE", "1"))


class TableDelay(DelayProcess):
    """Environment i draws table[i][0], table[i][1], ... (one entry per generated state)."""

    def __init__(self, table: list[list[int]], max_delay: int | None = None):
        self.table = torch.as_tensor(table, dtype=torch.long)
        self.max_delay = int(self.table.max()) if max_delay is None else max_delay

    def pmf(self) -> torch.Tensor:
        counts = torch.bincount(self.table.flatten(), minlength=self.max_delay + 1).double()
        return counts / counts.sum()

    def initial_state(self, batch, device="cpu"):
        assert batch == self.table.shape[0], "one table row per environment"
        return torch.zeros(batch, dtype=torch.long, device=device)

    def sample(self, batch, generator, state=None):
        rows = torch.arange(batch)
        return self.table[rows, state], state + 1


def wanted_action(step: torch.Tensor) -> torch.Tensor:
    """The test policy's action at episode step t: 0.01 (t + 1), never the no-op 0."""
    return 0.01 * (step + 1.0)


def step_policy(td: TensorDictBase) -> TensorDictBase:
    """A *test* policy that reads the true step to choose a known action (not an agent).

    For StepIndexEnv: every action dimension gets 0.01 (t + 1).
    """
    action = wanted_action(td.get("true_observation"))
    return td.set("action", action.expand_as(td.get("applied_action")).clone())


@pytest.fixture
def seed():
    torch.manual_seed(0)
    return 0


@dataclass
class Scenario:
    """A batch of instrumented environments with per-environment delays and episode lengths."""

    max_delay: int
    batch: int
    steps: int
    lengths: list[int]
    table: list[list[int]]  # delays of env i, one per generated state (or sent action)

    def delays(self) -> TableDelay:
        return TableDelay(self.table, max_delay=self.max_delay)

    def env(self, transform, **env_kwargs) -> TransformedEnv:
        base = StepIndexEnv(batch_size=(self.batch,), episode_length=self.lengths, **env_kwargs)
        return TransformedEnv(base, transform)


@st.composite
def scenarios(draw, max_delay=20, max_batch=8, max_steps=45, max_length=25) -> Scenario:
    """Random delays <= a random Δmax, batch sizes, rollout lengths and episode lengths (so
    environments reset at different steps)."""
    delta = draw(st.integers(0, max_delay))
    batch = draw(st.integers(1, max_batch))
    steps = draw(st.integers(1, max_steps))
    lengths = draw(st.lists(st.integers(1, max_length), min_size=batch, max_size=batch))
    # Enough delays for every state any environment can generate (resets included).
    n_delays = 2 * steps + 2
    row = st.lists(st.integers(0, delta), min_size=n_delays, max_size=n_delays)
    table = draw(st.lists(row, min_size=batch, max_size=batch))
    return Scenario(delta, batch, steps, lengths, table)
