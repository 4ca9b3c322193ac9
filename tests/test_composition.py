"""Composed by hand, the delay transforms never let wrong data through: a plain TorchRL loop
(Collector, replay buffer) stores the executed action, a policy reading a privileged entry is
refused in both call forms, the unsafe order of the two delays is refused, a transform used
outside an env says so in one line, ``flush`` marks the cut, and ``env.set_seed`` seeds the
delay streams (serial, parallel, either nesting)."""

from __future__ import annotations

import itertools

import pytest
import torch
from conftest import examples, scenarios
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, ParallelEnv, SerialEnv, StepCounter, TransformedEnv

from torchrl_delay import (
    CausalWriter,
    ConstantDelay,
    DelayedAction,
    DelayedObservation,
    UniformDelay,
    check_policy_keys,
    conservative_agent,
    normal_agent,
)
from torchrl_delay.policy_keys import privileged_keys
from torchrl_delay.testing import StepIndexEnv
from torchrl_delay.transforms import ArrivedReward


class _NonZeroPolicy(torch.nn.Module):
    """Actions that are never the no-op: 0.5 + 0.01 t from the true step (a test policy)."""

    def forward(self, step: torch.Tensor) -> torch.Tensor:
        return 0.5 + 0.01 * step


def _policy() -> TensorDictModule:
    return TensorDictModule(_NonZeroPolicy(), in_keys=["true_observation"], out_keys=["action"])


@pytest.mark.parametrize("batch", [(), (3,)])
def test_a_plain_collector_loop_stores_the_executed_action(batch):
    lengths = 7 if batch == () else [7, 9, 4]
    env = TransformedEnv(StepIndexEnv(batch_size=batch, episode_length=lengths),
                         Compose(StepCounter(), conservative_agent(UniformDelay(0, 4), seed=0)))
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=64)
    collector = Collector(env, _policy(), frames_per_batch=30, total_frames=120)
    for data in collector:
        buffer.extend(data.reshape(-1))
    collector.shutdown()
    stored = buffer[: len(buffer)]
    warmup = stored["delay_warmup"].squeeze(-1)
    assert warmup.any() and (~warmup).any()
    # what the env received at each step (it echoes it) is the action in the data
    torch.testing.assert_close(stored["action"], stored["next", "applied_action"], rtol=0,
                               atol=0)
    assert (stored["action"][warmup] == 0).all() and (stored["action"][~warmup] > 0).all()
    sample = buffer.sample()
    torch.testing.assert_close(sample["action"], sample["next", "applied_action"], rtol=0,
                               atol=0)


def test_an_action_that_cannot_be_written_in_place_is_said():
    env = TransformedEnv(StepIndexEnv(episode_length=50),
                         DelayedObservation(ConstantDelay(2), seed=0))
    td = env.reset()
    td["action"] = torch.ones(()).expand(1)  # an expanded view
    with pytest.warns(UserWarning, match="cannot be written in place"):
        env.step(td)
    grad = env.reset().set("action", torch.ones(1, requires_grad=True) * 0.5)
    assert env.step(grad)["action"].item() == 0.0  # a warm-up step: the no-op, written


# --- privilege declared -----------------------------------------------------------------------

def _instrumented_env() -> TransformedEnv:
    return TransformedEnv(
        StepIndexEnv(episode_length=50),
        Compose(DelayedAction(UniformDelay(0, 2), seed=1),
                DelayedObservation(UniformDelay(0, 3), seed=0, info="all"),
                ArrivedReward()))


@pytest.mark.parametrize("key", ["true_observation", "delay_drawn", "actuator_action",
                                 "true_return", ("next", "observation")])
@pytest.mark.parametrize("with_env", [True, False])
def test_every_declared_privileged_entry_is_refused_in_both_call_forms(key, with_env):
    env = _instrumented_env()
    with pytest.raises(ValueError, match=r"must not read .*privileged, declared by"):
        check_policy_keys([key], env if with_env else None)


def test_what_arrived_is_allowed_and_renamed_privileged_keys_are_refused_with_the_env():
    env = _instrumented_env()
    allowed = ["observation", "augmented_state", "action_history", "pending_actions",
               "delay_used_delay", "delay_return", "arrived_reward", "delayed_return"]
    assert check_policy_keys(allowed, env) == allowed
    renamed = TransformedEnv(StepIndexEnv(episode_length=50),
                             DelayedAction(ConstantDelay(1), applied_key="what_ran"))
    assert privileged_keys(renamed) == ["what_ran"]
    with pytest.raises(ValueError, match="'what_ran'"):
        check_policy_keys(["what_ran"], renamed)
    assert set(map(str, privileged_keys(env))) >= {"true_observation", "delay_drawn",
                                                    "actuator_action", "true_return"}


# --- the order of the two delays ----------------------------------------------------------------

def test_an_action_delay_after_the_observation_delay_is_refused_naming_the_order():
    wrong = TransformedEnv(StepIndexEnv(episode_length=50),
                           Compose(DelayedObservation(ConstantDelay(2), seed=0),
                                   DelayedAction(ConstantDelay(1), seed=1)))
    with pytest.raises(ValueError, match=r"Compose\(DelayedAction\(...\), DelayedObserva"):
        wrong.reset()
    nested = TransformedEnv(TransformedEnv(StepIndexEnv(episode_length=50),
                                           DelayedObservation(ConstantDelay(2), seed=0)),
                            DelayedAction(ConstantDelay(1), seed=1))
    with pytest.raises(ValueError, match="DelayedAction comes after DelayedObservation"):
        nested.reset()
    right = _instrumented_env()
    assert right.rollout(5).shape == (5,)


# --- outside an env -----------------------------------------------------------------------------

@pytest.mark.parametrize("make", [lambda: DelayedObservation(ConstantDelay(2)),
                                  lambda: DelayedAction(ConstantDelay(2))])
def test_a_delay_transform_outside_an_env_says_where_it_goes(make):
    td = TensorDict({"observation": torch.zeros(1), "action": torch.zeros(1)}, [])
    with pytest.raises(NotImplementedError, match=r"works inside an environment only: "
                                                  r"TransformedEnv\(env, "):
        make()(td)
    with pytest.raises(RuntimeError, match="works inside an environment only"):
        make().transform_observation_spec(StepIndexEnv().observation_spec.clone())
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), transform=make())
    with pytest.raises(RuntimeError, match=r"not .* as a replay buffer's transform"):
        buffer.extend(td.expand(3).clone())


# --- flush marks the cut ------------------------------------------------------------------------

def test_flush_stores_the_last_pending_transition_as_a_truncation():
    env = TransformedEnv(StepIndexEnv(batch_size=(2,), episode_length=100),
                         conservative_agent(ConstantDelay(3), seed=0))
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    writer = CausalWriter(buffer, 3)
    writer.extend(env.rollout(10, _policy(), break_when_any_done=False))
    assert writer.pending == 6
    assert writer.flush() == 6 and writer.pending == 0
    stored = buffer[: len(buffer)]
    last = stored["true_observation"].squeeze(-1) == 9  # each env's last step
    assert last.sum() == 2
    assert stored["next", "truncated"][last].all() and stored["next", "done"][last].all()
    assert not stored["next", "truncated"][~last].any()
    assert not stored["next", "terminated"].any()


# --- seeding through the env --------------------------------------------------------------------

def _drawn(env, seed: int) -> torch.Tensor:
    env.set_seed(seed)
    return env.rollout(30, break_when_any_done=False)["next", "delay_drawn"]


def _delayed(batch=None):
    def make():
        return TransformedEnv(StepIndexEnv(episode_length=100),
                              Compose(DelayedAction(UniformDelay(0, 2)),
                                      DelayedObservation(UniformDelay(0, 5), info="all")))
    return make if batch is None else batch


@pytest.mark.parametrize("nesting", ["single", "serial_inside", "serial_outside",
                                     "parallel_inside"])
def test_set_seed_seeds_the_delay_streams(nesting):
    def build():
        if nesting == "single":
            return _delayed()()
        if nesting == "serial_inside":
            return SerialEnv(2, _delayed())
        if nesting == "parallel_inside":
            return ParallelEnv(2, _delayed(), mp_start_method="fork")
        return TransformedEnv(SerialEnv(2, lambda: StepIndexEnv(episode_length=100)),
                              Compose(DelayedAction(UniformDelay(0, 2)),
                                      DelayedObservation(UniformDelay(0, 5), info="all")))

    first, second = build(), build()
    try:
        a, b = _drawn(first, 3), _drawn(second, 3)
        assert torch.equal(a, b) and a.unique().numel() > 1
        assert not torch.equal(_drawn(second, 4), a)
        assert torch.equal(_drawn(second, 3), a)  # the same seed again: the same stream
    finally:
        for env in (first, second):
            env.close()


# --- statistics-fitting transforms --------------------------------------------------------------

def test_a_normaliser_after_the_delay_is_warned_about_and_before_it_is_not():
    from torchrl.envs import ObservationNorm

    after = TransformedEnv(StepIndexEnv(episode_length=50),
                           Compose(DelayedObservation(ConstantDelay(2), seed=0),
                                   ObservationNorm(in_keys=["observation"], loc=0.0, scale=1.0)))
    with pytest.warns(UserWarning, match=r"ObservationNorm comes after DelayedObservation.*"
                                         r"put it before the delay"):
        after.reset()
    before = TransformedEnv(StepIndexEnv(episode_length=50),
                            Compose(ObservationNorm(in_keys=["observation"], loc=1.0, scale=2.0),
                                    DelayedObservation(ConstantDelay(2), seed=0)))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rollout = before.rollout(6, break_when_any_done=False)
    # the delay delays normalised states: the state used is the true one of 2 steps back
    true = rollout["next", "true_observation"]
    torch.testing.assert_close(rollout["next", "observation"][2:], true[:-2], rtol=0, atol=0)
    assert torch.equal(true.squeeze(-1), 2.0 * torch.arange(1.0, 7.0) + 1.0)  # s * 2 + 1


# --- random action delays x random observation delays, against a slow reference ---------------

def _reference_env_rows(rollout, table_actions, table_states, max_state_delay, env):
    """What one environment's agent sees and its actuator applies, from the timing contract
    run step by step on plain lists (tests/reference.py for the observation side; the
    most-recent-arrival actuator for the action side, over the actions the agent sent)."""
    from reference import views_for_episode

    steps = rollout["true_observation"][env, :, 0].long().tolist()
    starts = [k for k, t in enumerate(steps) if t == 0] + [len(steps)]
    state_cursor, views, applied = 0, [], []
    for begin, end in itertools.pairwise(starts):
        length = end - begin
        delays = table_states[env][state_cursor:state_cursor + length + 1]
        state_cursor += length + 1
        episode, _ = views_for_episode("normal", max_state_delay, max_state_delay, delays,
                                       lambda t: 0.5 + 0.01 * t)
        views.extend(episode[:length])
        sent = [0.5 + 0.01 * v.step if v.used >= 0 else 0.0 for v in episode[:length]]
        arrival = [t + table_actions[env][begin + t] for t in range(length)]
        for t in range(length):
            arrived = [n for n in range(t + 1) if arrival[n] <= t]
            applied.append(sent[max(arrived)] if arrived else 0.0)
    return views, applied


@settings(max_examples=examples(25), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scenarios(max_delay=6, max_batch=4, max_steps=30, max_length=12), st.data())
def test_random_action_and_observation_delays_match_a_reference(scenario, data):
    from conftest import TableDelay

    batch, steps = scenario.batch, scenario.steps
    action_max = data.draw(st.integers(0, 4))
    row = st.lists(st.integers(0, action_max), min_size=steps + 1, max_size=steps + 1)
    table_actions = data.draw(st.lists(row, min_size=batch, max_size=batch))
    unbatched = batch == 1 and data.draw(st.booleans())
    base = StepIndexEnv(batch_size=() if unbatched else (batch,),
                        episode_length=scenario.lengths[0] if unbatched else scenario.lengths)
    env = TransformedEnv(base, Compose(
        DelayedAction(TableDelay(table_actions, max_delay=action_max)),
        normal_agent(scenario.delays())))
    rollout = env.rollout(steps, _policy(), break_when_any_done=False)
    if unbatched:
        rollout = rollout.unsqueeze(0)
    for i in range(batch):
        views, applied = _reference_env_rows(rollout, table_actions, scenario.table,
                                             scenario.max_delay, i)
        used = [float(v.used) if v.used >= 0 else 0.0 for v in views]
        assert rollout["observation"][i, :, 0].tolist() == used
        history = torch.tensor([v.history for v in views])
        assert torch.allclose(rollout["action_history"][i, :, :, 0], history, atol=1e-6)
        got = rollout["next", "applied_action"][i, :, 0]
        assert torch.allclose(got, torch.tensor(applied), atol=1e-6), (got, applied)
        torch.testing.assert_close(rollout["next", "actuator_action"][i],
                                   rollout["next", "applied_action"][i])


def test_the_warmup_flag_is_emitted_whatever_info_asks_for():
    env = TransformedEnv(StepIndexEnv(episode_length=50),
                         DelayedObservation(UniformDelay(0, 3), seed=0, info=["return"]))
    rollout = env.rollout(6, _policy())
    assert rollout["delay_warmup"][:3].all() and not rollout["delay_warmup"][3:].any()
    with pytest.raises(ValueError, match=r"declared by DelayedObservation"):
        check_policy_keys(["true_observation"])


def test_the_dcac_vector_is_built_when_the_env_is_stepped_before_its_specs_are_read():
    from torchrl_delay import latest_agent
    from torchrl_delay.transforms import DelayedStateVector

    env = TransformedEnv(StepIndexEnv(episode_length=50),
                         Compose(latest_agent(UniformDelay(0, 2), seed=0), DelayedStateVector()))
    rollout = env.rollout(4, _policy())
    assert rollout["delayed_state"].shape == (4, 1 + 2 + 3)


# --- what a new user tried ------------------------------------------------------------------------

def test_the_delays_order_and_privilege_are_seen_inside_a_serial_env():
    inner = SerialEnv(2, lambda: TransformedEnv(
        StepIndexEnv(episode_length=50),
        DelayedObservation(ConstantDelay(2), seed=0, true_prefix="gt_")))
    wrong = TransformedEnv(inner, DelayedAction(ConstantDelay(1), seed=1))
    with pytest.raises(ValueError, match="DelayedAction comes after DelayedObservation"):
        wrong.reset()
    env = SerialEnv(2, lambda: TransformedEnv(
        StepIndexEnv(episode_length=50),
        DelayedObservation(ConstantDelay(2), seed=0, true_prefix="gt_")))
    env.reset()
    with pytest.raises(ValueError, match="'gt_observation'"):
        check_policy_keys(["gt_observation"], env)
    env.close()


def test_a_single_key_given_as_a_string_is_one_key():
    with pytest.raises(ValueError, match="'true_observation'"):
        check_policy_keys("true_observation")
    assert check_policy_keys("augmented_state") == ["augmented_state"]


def test_the_writer_refuses_an_empty_batch_and_keys_the_batch_lacks():
    env = TransformedEnv(StepIndexEnv(episode_length=50), conservative_agent(ConstantDelay(2)))
    batch = env.rollout(5, _policy())
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    with pytest.raises(ValueError, match=r"keys: \['nope'\] are not in the batch"):
        CausalWriter(buffer, 2, keys=["augmented_state", "nope"]).extend(batch)
    with pytest.raises(ValueError, match="a non-empty collector batch"):
        CausalWriter(buffer, 2).extend(batch[:0])


def test_a_normaliser_of_another_key_after_the_delay_is_not_warned_about():
    import warnings

    from torchrl.envs import ObservationNorm

    env = TransformedEnv(StepIndexEnv(episode_length=50),
                         Compose(DelayedObservation(ConstantDelay(2), seed=0),
                                 ObservationNorm(in_keys=["augmented_state"], loc=0.0,
                                                 scale=1.0)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset()
