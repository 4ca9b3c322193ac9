"""The paper's Figure 2 situation, worked out by hand, step by step.

Δmax = 3. The delays of s_0 ... s_9 are 2, 3, 1, 0, 3, 1, 2, 0, 1, 0, so the states arrive at

    s_0 -> 2, s_1 -> 4, s_2 -> 3, s_3 -> 3, s_4 -> 7, s_5 -> 6, s_6 -> 8, s_7 -> 7, ...

s_2 and s_3 arrive together at step 3, before s_1 (out of order); s_4 and s_7 together at 7.
"""

from __future__ import annotations

import torch
from conftest import step_policy
from torchrl.envs import TransformedEnv

from torchrl_delay import DelayedObservation, TraceDelay
from torchrl_delay.testing import StepIndexEnv

FIGURE_2_DELAYS = [2, 3, 1, 0, 3, 1, 2, 0, 1, 0, 0, 0]
STEPS = 11


def run(rule: str):
    transform = DelayedObservation(
        TraceDelay(FIGURE_2_DELAYS, max_delay=3), rule, max_delay=3, info="all"
    )
    env = TransformedEnv(StepIndexEnv(), transform)
    rollout = env.rollout(STEPS, step_policy)
    return rollout, transform


def column(rollout, key):
    return rollout[key].reshape(STEPS, -1)[:, 0].tolist()


def test_conservative_uses_each_state_exactly_max_delay_steps_after_generation():
    rollout, _ = run("conservative")
    # t:                        0   1   2  3  4  5  6  7  8  9  10
    assert column(rollout, "delay_used_step") == [-1, -1, -1, 0, 1, 2, 3, 4, 5, 6, 7]
    assert column(rollout, "delay_warmup") == [True] * 3 + [False] * 8
    # The observation the policy sees is s_{t-3} (zeros during warm-up).
    assert column(rollout, "observation") == [0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7]
    assert column(rollout, "delay_used_delay") == [0, 0, 0, 2, 3, 1, 0, 3, 1, 2, 0]
    # Executed actions: no-ops during warm-up, then the policy's 0.01 (t + 1).
    applied = column(rollout, ("next", "applied_action"))
    expected = [0.0, 0.0, 0.0] + [0.01 * (t + 1) for t in range(3, STEPS)]
    assert torch.allclose(torch.tensor(applied), torch.tensor(expected))
    # x_5 = (s_2, a_2, a_3, a_4) = (2, noop, 0.04, 0.05).
    x_5 = rollout["augmented_state"][5].tolist()
    assert torch.allclose(torch.tensor(x_5), torch.tensor([2.0, 0.0, 0.04, 0.05]))


def test_normal_agent_uses_states_in_order_one_at_most_per_step():
    rollout, _ = run("normal")
    # s_0 arrives at 2; s_1 only at 4, so s_2 and s_3 (arrived at 3) wait behind it.
    # t:                        0   1  2  3  4  5  6  7  8  9  10
    assert column(rollout, "delay_used_step") == [-1, -1, 0, 0, 1, 2, 3, 4, 5, 6, 7]
    assert column(rollout, "state_age") == [0, 0, 2, 3, 3, 3, 3, 3, 3, 3, 3]
    # At t = 3 the augmented state is (s_0, a_0, a_1, a_2): the whole 3-action history.
    assert rollout["action_history_mask"][3].tolist() == [True, True, True]
    # At t = 2 it is (s_0, a_0, a_1): the oldest history slot (before the episode) is masked.
    assert rollout["action_history_mask"][2].tolist() == [False, True, True]
    # Nothing usable at t = 0, 1: no-ops; from t = 2 on the policy acts.
    applied = column(rollout, ("next", "applied_action"))
    assert applied[:2] == [0.0, 0.0]
    assert abs(applied[2] - 0.03) < 1e-6


def test_latest_agent_jumps_to_the_newest_arrival_and_counts_what_it_skips():
    rollout, transform = run("latest")
    # t = 3: s_2 and s_3 arrive together -> uses s_3, skipping s_1 (not yet there) and s_2.
    # t = 4: s_1 arrives but is older -> still s_3. t = 6: s_5 (skips s_4). t = 7: s_7
    # arrives with s_4 -> s_7 (skips s_6). t = 9: s_8 (arrived at 9).
    # t:                        0   1  2  3  4  5  6  7  8  9  10
    assert column(rollout, "delay_used_step") == [-1, -1, 0, 3, 3, 3, 5, 7, 7, 9, 10]
    assert column(rollout, "state_age") == [0, 0, 2, 0, 1, 2, 1, 0, 1, 0, 0]
    # skipped so far: s_1, s_2, s_4, s_6 and s_8 (overtaken by s_9 at t = 9)
    assert transform.skipped_states.tolist() == [5]


def test_no_rule_uses_a_state_before_it_arrived():
    for rule in ("conservative", "normal", "latest"):
        rollout, _ = run(rule)
        used = torch.tensor(column(rollout, "delay_used_step"))
        used_delay = torch.tensor(column(rollout, "delay_used_delay"))
        steps = torch.arange(STEPS)
        valid = used >= 0
        assert (used[valid] + used_delay[valid] <= steps[valid]).all(), rule
        # and the used delay is the one the trace gave that state
        assert used_delay[valid].tolist() == [FIGURE_2_DELAYS[u] for u in used[valid].tolist()]
