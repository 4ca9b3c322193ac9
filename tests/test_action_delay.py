"""Action delay: the actuator applies the most recent action that has arrived, and a constant
action delay is equivalent to the same constant observation delay."""

from __future__ import annotations

import torch
from conftest import examples, scenarios
from hypothesis import HealthCheck, given, settings
from tensordict.nn import TensorDictModule
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_delay import (
    ConstantDelay,
    DelayedAction,
    TraceDelay,
    UniformDelay,
    constant_delay_agent,
)
from torchrl_delay.testing import StepIndexEnv


def test_actuator_applies_the_most_recent_arrived_action_hand_worked():
    # a_t is sent at t and arrives at t + e_t: a_0 -> 2, a_1 -> 1, a_2 -> 5, a_3 -> 4,
    # a_4 -> 4, a_5 -> 5, a_6 -> 6. The late a_0 and a_2 never override a newer action.
    transform = DelayedAction(TraceDelay([2, 0, 3, 1, 0, 0, 0], max_delay=3))
    env = TransformedEnv(StepIndexEnv(), transform)
    rollout = env.rollout(7, step_like)
    applied = rollout["next", "applied_action"][:, 0].tolist()
    sent = [0.01 * (t + 1) for t in range(7)]
    expected = [0.0, sent[1], sent[1], sent[1], sent[4], sent[5], sent[6]]
    torch.testing.assert_close(torch.tensor(applied), torch.tensor(expected))
    # the transform reports what the base environment received (StepIndexEnv echoes it)
    torch.testing.assert_close(
        rollout["next", "actuator_action"], rollout["next", "applied_action"]
    )
    # pending actions: the last 3 sent, oldest first (no-ops before the episode)
    torch.testing.assert_close(
        rollout["pending_actions"][4, :, 0], torch.tensor([sent[1], sent[2], sent[3]])
    )


def step_like(td):
    """Sends 0.01 (t + 1) at step t, reading t from the instrumented observation."""
    return td.set("action", 0.01 * (td["observation"] + 1.0))


def test_specs_pass_with_random_action_delays():
    check_env_specs(
        TransformedEnv(GymEnv("HalfCheetah-v5"), DelayedAction(UniformDelay(0, 3), seed=0))
    )


def test_constant_action_delay_equals_constant_observation_delay():
    """Total delay is what matters: with delay Δ on the actions, (s_t, a_{t-Δ}, ..., a_{t-1})
    is exactly the augmented state x_{t+Δ} of the observation-delay MDP with delay Δ."""
    delay = 4
    obs_env = TransformedEnv(GymEnv("HalfCheetah-v5"), constant_delay_agent(delay))
    act_env = TransformedEnv(GymEnv("HalfCheetah-v5"), DelayedAction(ConstantDelay(delay)))
    torch.manual_seed(0)
    layer = torch.nn.Linear(17 + 6 * delay, 6, dtype=torch.float64)

    def policy_of(flat):
        return torch.tanh(layer(flat)).float()

    obs_policy = TensorDictModule(policy_of, in_keys=["augmented_state"], out_keys=["action"])
    act_policy = TensorDictModule(
        lambda obs, pending: policy_of(torch.cat([obs, pending.flatten(-2).double()], -1)),
        in_keys=["observation", "pending_actions"],
        out_keys=["action"],
    )
    steps = 30
    with torch.no_grad():
        obs_env.set_seed(0)
        a = obs_env.rollout(steps + delay, obs_policy)
        act_env.set_seed(0)
        b = act_env.rollout(steps, act_policy)
    # The same actions reach the plant, so the true trajectories coincide...
    torch.testing.assert_close(
        a["next", "true_observation"][:steps], b["next", "observation"], rtol=0, atol=0
    )
    torch.testing.assert_close(a["next", "reward"][:steps], b["next", "reward"], rtol=0, atol=0)
    # ...and the agent's input at t + Δ (observation delay) is its input at t (action delay).
    act_inputs = torch.cat([b["observation"], b["pending_actions"].flatten(-2).double()], -1)
    torch.testing.assert_close(a["augmented_state"][delay:], act_inputs, rtol=0, atol=0)


def test_action_delay_resets_per_environment():
    env = TransformedEnv(
        StepIndexEnv(batch_size=(2,), episode_length=[3, 100]), DelayedAction(ConstantDelay(2))
    )
    rollout = env.rollout(6, step_like, break_when_any_done=False)
    applied = rollout["next", "applied_action"][..., 0]
    wanted = 0.01 * (rollout["observation"][..., 0] + 1)
    # env 0 restarts at step 3: the first two actions of its new episode are no-ops again
    torch.testing.assert_close(applied[0], torch.tensor([0, 0, wanted[0, 0], 0, 0, wanted[0, 3]]))
    torch.testing.assert_close(applied[1, 2:], wanted[1, :4])


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(max_delay=10, max_batch=5, max_steps=40, max_length=15))
def test_actuator_matches_a_reference_over_random_delays_and_resets(scenario):
    batch, steps, table = scenario.batch, scenario.steps, scenario.table
    env = scenario.env(DelayedAction(scenario.delays()))
    rollout = env.rollout(steps, step_like, break_when_any_done=False)
    for i in range(batch):
        step = rollout["observation"][i, :, 0].long().tolist()
        applied = rollout["next", "applied_action"][i, :, 0]
        expected, sent, arrival = [], [], []
        for k, t in enumerate(step):  # k: rollout step (one delay drawn per sent action)
            if t == 0:
                sent, arrival = [], []
            sent.append(0.01 * (t + 1))
            arrival.append(t + table[i][k])
            arrived = [n for n in range(t + 1) if arrival[n] <= t]
            expected.append(sent[max(arrived)] if arrived else 0.0)
        torch.testing.assert_close(applied, torch.tensor(expected), rtol=0, atol=1e-6)
