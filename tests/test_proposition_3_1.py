"""Proposition 3.1, bitwise: under any delays <= Δmax, the conservative agent's inputs are
identical to those of an agent facing the constant delay Δmax (same seed, same policy)."""

from __future__ import annotations

import pytest
import torch
from conftest import examples, scenarios
from hypothesis import HealthCheck, given, settings
from tensordict.nn import TensorDictModule
from torchrl.envs import GymEnv, SerialEnv, TransformedEnv

from torchrl_delay import (
    ConstantDelay,
    CorrelatedDelay,
    DelayedObservation,
    EmpiricalDelay,
    TraceDelay,
    TruncatedPoissonDelay,
    UniformDelay,
    check_policy_keys,
    conservative_agent,
    constant_delay_agent,
)
from torchrl_delay.testing import StepIndexEnv

POLICY_INPUTS = ("observation", "action_history", "augmented_state", "delay_warmup")
COMPARED = (
    *POLICY_INPUTS,
    "true_observation",
    "action",
    ("next", "reward"),
    ("next", "true_observation"),
    ("next", "augmented_state"),
)


def linear_policy(flat_size: int, action_dim: int, dtype) -> TensorDictModule:
    """A fixed deterministic policy of the augmented state (so actions depend on the inputs)."""
    torch.manual_seed(123)
    layer = torch.nn.Linear(flat_size, action_dim, dtype=dtype)
    module = TensorDictModule(
        torch.nn.Sequential(layer, torch.nn.Tanh()),
        in_keys=["augmented_state"],
        out_keys=["action"],
    )
    return module


def rollout(env, policy, steps, seed=0):
    env.set_seed(seed)
    with torch.no_grad():
        return env.rollout(steps, policy, break_when_any_done=False)


def assert_identical(a, b):
    for key in COMPARED:
        assert a[key].dtype == b[key].dtype, key
        assert torch.equal(a[key], b[key]), key


MAX_DELAY = 5
RANDOM_PROCESSES = [
    UniformDelay(0, MAX_DELAY),
    UniformDelay(1, MAX_DELAY),
    TruncatedPoissonDelay(2.0, MAX_DELAY),
    EmpiricalDelay([0.5, 0.0, 0.0, 0.0, 0.0, 0.5]),
    TraceDelay([5, 0, 3, 3, 1, 4, 0, 2], max_delay=MAX_DELAY),
    CorrelatedDelay(UniformDelay(0, MAX_DELAY), p_hold=0.8),
]


@pytest.mark.parametrize("process", RANDOM_PROCESSES, ids=repr)
def test_conservative_inputs_equal_constant_delay_inputs_on_half_cheetah(process):
    def make(transform):
        return TransformedEnv(GymEnv("HalfCheetah-v5"), transform)

    # info="all" draws and checks every arrival; the constant-delay agent is the baseline.
    random_env = make(conservative_agent(process, max_delay=MAX_DELAY, info="all", seed=1))
    constant_env = make(constant_delay_agent(MAX_DELAY))
    policy = linear_policy(
        random_env.observation_spec["augmented_state"].shape[-1], 6, torch.float64
    )
    check_policy_keys(policy, random_env)
    a = rollout(random_env, policy, 40)
    b = rollout(constant_env, policy, 40)
    assert_identical(a, b)
    # The random delays were real: simulated (info="all") and varied.
    used_delay = a["delay_used_delay"][~a["delay_warmup"]]
    if process.pmf().max() < 1:
        assert used_delay.unique().numel() > 1


def test_conservative_inputs_equal_constant_delay_inputs_on_batched_half_cheetah():
    def make(transform):
        return TransformedEnv(SerialEnv(2, lambda: GymEnv("HalfCheetah-v5")), transform)

    random_env = make(conservative_agent(UniformDelay(0, MAX_DELAY), info="all", seed=3))
    constant_env = make(constant_delay_agent(MAX_DELAY))
    policy = linear_policy(
        random_env.observation_spec["augmented_state"].shape[-1], 6, torch.float64
    )
    assert_identical(rollout(random_env, policy, 30), rollout(constant_env, policy, 30))


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(max_delay=12, max_batch=6, max_steps=40, max_length=20))
def test_conservative_inputs_equal_constant_delay_inputs_on_the_instrumented_env(scenario):
    max_delay = scenario.max_delay

    def make(process, **kwargs):
        transform = DelayedObservation(process, max_delay=max_delay, **kwargs)
        return scenario.env(transform, action_dim=2)

    random_env = make(scenario.delays(), info="all")
    constant_env = make(ConstantDelay(max_delay))
    policy = linear_policy(
        random_env.observation_spec["augmented_state"].shape[-1], 2, torch.float32
    )
    a = rollout(random_env, policy, scenario.steps)
    b = rollout(constant_env, policy, scenario.steps)
    for key in (*POLICY_INPUTS, ("next", "applied_action"), ("next", "augmented_state")):
        assert torch.equal(a[key], b[key]), key


def test_the_normal_agent_has_no_such_equivalence():
    """A control: the same comparison tells random from constant delays for the normal rule."""

    def make(process):
        env = StepIndexEnv(batch_size=(2,), action_dim=1)
        return TransformedEnv(env, DelayedObservation(process, "normal", max_delay=MAX_DELAY))

    policy = linear_policy(1 + MAX_DELAY, 1, torch.float32)
    a = rollout(make(UniformDelay(0, MAX_DELAY)), policy, 30)
    b = rollout(make(ConstantDelay(MAX_DELAY)), policy, 30)
    assert not torch.equal(a["observation"], b["observation"])
