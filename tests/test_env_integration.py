"""The transforms inside TorchRL: specs, batched and parallel environments, partial resets,
the policy-key guard, and the errors bad arguments raise."""

from __future__ import annotations

from functools import partial

import pytest
import torch
from conftest import TableDelay, step_policy
from tensordict.nn import TensorDictModule
from torchrl.envs import GymEnv, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_delay import (
    ConstantDelay,
    DelayedAction,
    DelayedObservation,
    LogNormalDelay,
    UniformDelay,
    check_policy_keys,
    conservative_agent,
    latest_agent,
    normal_agent,
)
from torchrl_delay.testing import StepIndexEnv

RULES = ("conservative", "normal", "latest")


@pytest.mark.parametrize("rule", RULES)
def test_specs_pass_check_env_specs_on_half_cheetah(rule):
    env = TransformedEnv(
        GymEnv("HalfCheetah-v5"), DelayedObservation(UniformDelay(0, 4), rule, info="all")
    )
    check_env_specs(env)


@pytest.mark.parametrize("rule", RULES)
def test_specs_pass_outside_and_inside_a_serial_env(rule):
    def delayed(seed):
        return DelayedObservation(UniformDelay(0, 3), rule, info="all", seed=seed)

    outside = TransformedEnv(SerialEnv(3, lambda: StepIndexEnv(episode_length=5)), delayed(0))
    check_env_specs(outside)
    inside = SerialEnv(
        2,
        [
            lambda: TransformedEnv(StepIndexEnv(episode_length=4), delayed(1)),
            lambda: TransformedEnv(StepIndexEnv(episode_length=7), delayed(2)),
        ],
    )
    check_env_specs(inside)
    # The directly wrapped env too (an unregistered key can hide inside a batched env).
    check_env_specs(TransformedEnv(StepIndexEnv(episode_length=4), delayed(3)))


def test_multidimensional_batches_keep_their_shape():
    env = TransformedEnv(
        StepIndexEnv(batch_size=(2, 3), episode_length=4),
        DelayedObservation(UniformDelay(0, 2), "normal", info="all", seed=0),
    )
    check_env_specs(env)
    rollout = env.rollout(9, step_policy, break_when_any_done=False)
    assert rollout["action_history"].shape == (2, 3, 9, 2, 1)
    assert rollout["delay_used_step"].shape == (2, 3, 9, 1)


def test_partial_resets_are_the_same_inside_and_outside_a_serial_env():
    """Transform per worker (batch ()) or over the batch (batch (N,)): identical views."""
    lengths = [3, 5, 8]
    table = [[(3 * i + n) % 4 for n in range(60)] for i in range(3)]

    def per_env_delay(i):
        return TableDelay([table[i]], max_delay=3)

    outside = TransformedEnv(
        StepIndexEnv(batch_size=(3,), episode_length=lengths),
        DelayedObservation(TableDelay(table, max_delay=3), "normal", info="all"),
    )
    inside = SerialEnv(
        3,
        [
            (
                lambda i=i: TransformedEnv(
                    StepIndexEnv(episode_length=lengths[i]),
                    DelayedObservation(per_env_delay(i), "normal", info="all"),
                )
            )
            for i in range(3)
        ],
    )
    a = outside.rollout(20, step_policy, break_when_any_done=False)
    b = inside.rollout(20, step_policy, break_when_any_done=False)
    for key in (
        "observation",
        "delay_used_step",
        "action_history",
        "action_history_mask",
        "augmented_state",
        ("next", "applied_action"),
    ):
        assert torch.equal(a[key], b[key]), key
    # environments really did reset at different steps
    assert (a["true_observation"][:, :, 0] == 0).sum(1).tolist() == [7, 4, 3]


def test_parallel_env_with_the_transform_outside_matches_serial():
    """The real multiprocess ParallelEnv under the transform gives what SerialEnv gives."""

    def make(batched):
        base = batched(2, partial(StepIndexEnv, episode_length=6))
        return TransformedEnv(base, DelayedObservation(UniformDelay(0, 3), info="all", seed=5))

    parallel = make(ParallelEnv)
    try:
        check_env_specs(parallel)
        parallel.set_seed(0)
        a = parallel.rollout(15, step_policy, break_when_any_done=False)
    finally:
        parallel.close()
    serial = make(SerialEnv)
    serial.set_seed(0)
    b = serial.rollout(15, step_policy, break_when_any_done=False)
    for key in ("observation", "delay_used_step", "augmented_state"):
        assert torch.equal(a[key], b[key]), key


def delayed_worker(episode_length: int, seed: int) -> TransformedEnv:
    """One ParallelEnv worker with its own transform and its own seed (picklable)."""
    return TransformedEnv(
        StepIndexEnv(episode_length=episode_length),
        DelayedObservation(UniformDelay(0, 2), info="all", seed=seed),
    )


def test_parallel_env_with_the_transform_inside_each_worker():
    env = ParallelEnv(2, [partial(delayed_worker, 5, 1), partial(delayed_worker, 7, 2)])
    try:
        check_env_specs(env)
        rollout = env.rollout(12, step_policy, break_when_any_done=False)
    finally:
        env.close()
    used = rollout["delay_used_step"][..., 0]
    steps = rollout["true_observation"][..., 0]
    # conservative with Δ = 2: the used state is always t - 2 (or nothing yet)
    assert torch.equal(used, torch.where(steps >= 2, steps - 2, -1).long())


def test_rollout_keeps_earlier_frames_intact():
    """Outputs are fresh tensors: later steps never overwrite what earlier frames hold."""
    env = TransformedEnv(StepIndexEnv(), DelayedObservation(ConstantDelay(0), info="all"))
    rollout = env.rollout(6, step_policy)
    assert rollout["observation"][:, 0].tolist() == [0, 1, 2, 3, 4, 5]


def test_policy_reading_only_delayed_keys_is_blind_to_the_true_state():
    env = TransformedEnv(GymEnv("HalfCheetah-v5"), conservative_agent(UniformDelay(0, 3)))
    torch.manual_seed(0)
    policy = TensorDictModule(
        torch.nn.Linear(env.observation_spec["augmented_state"].shape[-1], 6, dtype=torch.float64),
        in_keys=["augmented_state"],
        out_keys=["action"],
    )
    assert check_policy_keys(policy, env) == ["augmented_state"]
    td = env.reset()
    for _ in range(5):
        td = env.step(policy(td))["next"]
    perturbed = td.clone()
    perturbed["true_observation"] = perturbed["true_observation"] + 100.0
    assert torch.equal(policy(td.clone())["action"], policy(perturbed)["action"])
    for bad in (
        ["true_observation"],
        [("next", "observation")],
        ["observation", "true_observation"],
    ):
        with pytest.raises(ValueError, match="must not read"):
            check_policy_keys(bad, env)
    with pytest.raises(ValueError, match="must not read"):
        check_policy_keys(["true_observation"])  # without an env: by the prefix


def test_true_state_never_reaches_a_policy_built_from_the_default_keys():
    env = TransformedEnv(StepIndexEnv(), normal_agent(UniformDelay(0, 3), seed=0))
    rollout = env.rollout(12, step_policy)
    # the key the agent reads lags behind the truth whenever a state is late
    assert (rollout["observation"] <= rollout["true_observation"]).all()


# ----------------------------------------------------------------------- late states
def test_late_states_raise_by_default_and_name_the_remedy():
    env = TransformedEnv(
        StepIndexEnv(), DelayedObservation(LogNormalDelay(1.5, 1.0, 40), max_delay=2, seed=0)
    )
    with pytest.raises(RuntimeError, match="late='reuse'"):
        env.rollout(50, step_policy)


def test_a_late_state_inside_a_batched_env_names_the_labelled_worker():
    def worker(index: int, delay: int):
        return lambda: TransformedEnv(StepIndexEnv(), DelayedObservation(
            ConstantDelay(delay), max_delay=2, check_arrivals=True, label=f"worker {index}"))

    env = SerialEnv(2, [worker(0, 1), worker(1, 3)])  # only worker 1's delays exceed Δ = 2
    with pytest.raises(RuntimeError, match=r"worker 1: state s_0 of environment 0 had not "
                                           r"arrived at step 2 \(max_delay=2\)"):
        env.rollout(5, step_policy)


def test_check_arrivals_is_the_conservative_rules_and_cannot_be_turned_off_where_needed():
    with pytest.raises(ValueError, match="check_arrivals=False: the delay process reaches 3"):
        DelayedObservation(ConstantDelay(3), max_delay=2, check_arrivals=False)
    with pytest.raises(ValueError, match="check_arrivals is the conservative rule's"):
        DelayedObservation(ConstantDelay(3), "normal", check_arrivals=True)
    skipped = DelayedObservation(ConstantDelay(2), max_delay=2)
    checked = DelayedObservation(ConstantDelay(2), max_delay=2, check_arrivals=True)
    assert not skipped.draws_delays and checked.draws_delays


def test_late_states_are_reused_and_counted():
    process = LogNormalDelay(1.0, 0.8, 30)
    pseudo_max = process.quantile(0.9)
    transform = DelayedObservation(process, max_delay=pseudo_max, late="reuse", seed=0, info="all")
    env = TransformedEnv(StepIndexEnv(batch_size=(4,)), transform)
    rollout = env.rollout(200, step_policy)
    late = rollout["next", "delay_late_count"][:, -1, 0]
    assert torch.equal(late, transform.late_states)
    assert (late > 0).all()
    # a reused state is older than t - Δ, never newer, and has arrived
    used = rollout["delay_used_step"][..., 0]
    steps = rollout["true_observation"][..., 0].long()
    active = used >= 0
    assert (used[active] <= steps[active] - pseudo_max).all()
    assert ((used + rollout["delay_used_delay"][..., 0])[active] <= steps[active]).all()
    # roughly the tail mass beyond the pseudo-maximum is late
    fraction = float(late.sum()) / (4 * (200 - pseudo_max))
    tail = float(process.pmf()[pseudo_max + 1 :].sum())
    assert abs(fraction - tail) < 0.05


# ----------------------------------------------------------------------- bad input
TRANSFORM_ERRORS = [
    (
        lambda: DelayedObservation(UniformDelay(0, 3), max_delay=-1),
        ValueError,
        "max_delay must be a non-negative integer",
    ),
    (
        lambda: DelayedObservation(UniformDelay(0, 3), max_delay=2.5),
        ValueError,
        "max_delay must be a non-negative integer",
    ),
    (
        lambda: DelayedObservation(UniformDelay(0, 3), rule="optimistic"),
        ValueError,
        "rule must be one of",
    ),
    (
        lambda: DelayedObservation(UniformDelay(0, 3), late="drop"),
        ValueError,
        "late must be one of",
    ),
    (
        lambda: DelayedObservation(UniformDelay(0, 3), warmup_action="zero"),
        ValueError,
        "warmup_action must be one of",
    ),
    (
        lambda: DelayedObservation(UniformDelay(0, 3), info=["arrivals"]),
        ValueError,
        "info entries must be among",
    ),
    (lambda: DelayedObservation(5), ValueError, "delay must be a torchrl_delay.delays"),
    (
        lambda: DelayedObservation(UniformDelay(0, 3), in_keys=[]),
        ValueError,
        "in_keys must name at least one",
    ),
    (lambda: DelayedAction("uniform"), ValueError, "delay must be a torchrl_delay.delays"),
]


@pytest.mark.parametrize(
    ("make", "error", "message"), TRANSFORM_ERRORS, ids=[m for _, _, m in TRANSFORM_ERRORS]
)
def test_bad_transform_arguments_raise(make, error, message):
    with pytest.raises(error, match=message):
        make()


def test_a_key_the_environment_does_not_have_is_named():
    env = TransformedEnv(StepIndexEnv(), DelayedObservation(UniformDelay(0, 2), in_keys=["pixels"]))
    with pytest.raises(KeyError, match="'pixels' is not an observation of the environment"):
        env.observation_spec  # noqa: B018
    with pytest.raises(KeyError, match=r"\['pixels'\] are not observations of the environment"):
        env.reset()


def test_a_noop_of_the_wrong_shape_is_refused():
    env = TransformedEnv(
        StepIndexEnv(action_dim=2),
        DelayedObservation(UniformDelay(0, 2), noop_action=[0.0, 0.0, 0.0]),
    )
    with pytest.raises(ValueError, match="noop_action of shape"):
        env.reset()


def test_random_warmup_executes_random_actions_within_bounds():
    env = TransformedEnv(
        StepIndexEnv(action_dim=3),
        DelayedObservation(ConstantDelay(4), warmup_action="random", seed=0),
    )
    rollout = env.rollout(6, step_policy)
    applied = rollout["next", "applied_action"]
    warmup, after = applied[:4], applied[4:]
    assert (warmup.abs() <= 1).all() and warmup.std() > 0.1  # uniform on [-1, 1]
    torch.testing.assert_close(after[:, 0], torch.tensor([0.05, 0.06]))


def test_random_warmup_needs_bounded_actions():
    from torchrl.data import Unbounded

    base = StepIndexEnv()
    base.action_spec = Unbounded(shape=(1,), dtype=torch.float32)
    env = TransformedEnv(base, DelayedObservation(UniformDelay(0, 2), warmup_action="random"))
    with pytest.raises(ValueError, match="warmup_action='random' needs a bounded action spec"):
        env.reset()


def test_a_batch_that_does_not_match_the_queue_is_refused():
    transform = DelayedObservation(UniformDelay(0, 2))
    env = TransformedEnv(StepIndexEnv(batch_size=(3,)), transform)
    env.reset()
    td = env.reset()
    with pytest.raises(ValueError, match="does not match the batch size"):
        transform._step(td[:2], env.base_env.step(td.set("action", torch.zeros(3, 1)))["next"][:2])


def test_a_delay_process_that_returns_the_wrong_batch_is_refused():
    env = TransformedEnv(
        StepIndexEnv(batch_size=(3,)), DelayedObservation(TableDelay([[0, 1, 2]] * 3), info="all")
    )
    env.base_env.batch_size  # noqa: B018
    env.transform.delay.initial_state = lambda batch, device="cpu": torch.zeros(
        batch, dtype=torch.long
    )
    env.transform.delay.sample = lambda batch, generator, state=None: (
        torch.zeros(batch + 1, dtype=torch.long),
        state,
    )
    with pytest.raises(ValueError, match=r"returned delays of shape \(4,\)"):
        env.reset()


def test_an_action_of_the_wrong_shape_is_refused():
    env = TransformedEnv(
        StepIndexEnv(batch_size=(2,), action_dim=3), DelayedObservation(UniformDelay(0, 2))
    )
    td = env.reset()
    with pytest.raises(ValueError, match=r"the action has shape \(2, 1\)"):
        env.step(td.set("action", torch.zeros(2, 1)))


def test_partial_steps_are_refused_with_a_clear_message():
    env = TransformedEnv(StepIndexEnv(batch_size=(2,)), latest_agent(UniformDelay(0, 2)))
    td = env.reset()
    td["_step"] = torch.tensor([True, False])
    with pytest.raises(ValueError, match="does not support partial steps"):
        env.step(step_policy(td))


def test_works_under_a_torchrl_collector_with_partial_resets():
    from torchrl.collectors import Collector

    env = TransformedEnv(
        StepIndexEnv(batch_size=(2,), episode_length=[4, 7]),
        conservative_agent(UniformDelay(0, 2), seed=0, info=["used_step"]),
    )
    collector = Collector(env, step_policy, frames_per_batch=20, total_frames=40)
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    for batch in batches:
        steps = batch["true_observation"][..., 0].long()
        used = batch["delay_used_step"][..., 0]
        assert torch.equal(used, torch.where(steps >= 2, steps - 2, -1))


def test_observation_and_action_delay_compose():
    from torchrl.envs import Compose

    env = TransformedEnv(
        StepIndexEnv(batch_size=(2,), episode_length=[5, 9]),
        Compose(
            DelayedAction(ConstantDelay(1)),
            DelayedObservation(UniformDelay(0, 2), info="all", seed=0),
        ),
    )
    check_env_specs(env)
    rollout = env.rollout(12, step_policy, break_when_any_done=False)
    # the actuator lags the agent's executed action by one step
    executed = rollout["next", "action_history"][..., -1, 0]
    applied = rollout["next", "actuator_action"][..., 0]
    same_episode = rollout["true_observation"][..., 1:, 0] > 0
    assert torch.equal(applied[:, 1:][same_episode], executed[:, :-1][same_episode])


DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA device"))]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("rule", RULES)
def test_runs_on_the_environment_device(device, rule):
    """Device-agnostic: the queue lives where the environment's tensors live (CUDA when the
    machine has it; CI has only the CPU)."""
    env = TransformedEnv(
        StepIndexEnv(batch_size=(3,), episode_length=[4, 6, 9], device=device),
        DelayedObservation(UniformDelay(0, 3), rule, info="all", seed=0),
    )
    rollout = env.rollout(10, step_policy, break_when_any_done=False)
    assert rollout["augmented_state"].device.type == device
    assert env.transform._queue.arrival.device.type == device
    # the same outputs as on the CPU (on the CPU: as a second, separately built run)
    reference = TransformedEnv(
        StepIndexEnv(batch_size=(3,), episode_length=[4, 6, 9]),
        DelayedObservation(UniformDelay(0, 3), rule, info="all", seed=0),
    ).rollout(10, step_policy, break_when_any_done=False)
    for key in ("augmented_state", "delay_used_step", "delay_drawn"):
        assert torch.equal(rollout[key].cpu(), reference[key]), key
    assert int(reference["delay_drawn"].max()) > 0  # the delays were drawn and used


def test_several_entries_are_delayed_together():
    """Two delayed entries use the same state: s_u's step and the action that produced it."""
    transform = DelayedObservation(
        UniformDelay(0, 3),
        "normal",
        in_keys=["observation", "applied_action"],
        seed=0,
        info=["used_step"],
    )
    env = TransformedEnv(StepIndexEnv(action_dim=2), transform)
    rollout = env.rollout(15, step_policy)
    used = rollout["delay_used_step"][:, 0]
    assert torch.equal(rollout["observation"][:, 0].long(), used.clamp_min(0))
    # s_u carries the action that generated it: a_{u-1} as executed (zeros for s_0). The
    # env's own echo of a_t is the true entry of the next state (the plain key is delayed).
    executed = rollout["next", "true_applied_action"]
    expected = torch.stack([executed[u - 1] if u >= 1 else torch.zeros(2) for u in used.tolist()])
    torch.testing.assert_close(rollout["applied_action"], expected)
    torch.testing.assert_close(rollout["true_applied_action"][1:], executed[:-1])
    assert rollout["augmented_state"].shape[-1] == 1 + 2 + 3 * 2


def test_gymnasium_vector_env_resets_are_per_environment():
    env = TransformedEnv(
        GymEnv("InvertedPendulum-v5", num_envs=2),
        conservative_agent(UniformDelay(0, 3), seed=0, info=["used_step"]),
    )
    try:
        rollout = env.rollout(60, break_when_any_done=False)
    finally:
        env.close()
    used = rollout["delay_used_step"][..., 0]
    done = rollout["next", "done"][..., 0]
    assert (done.sum(1) >= 2).all()  # InvertedPendulum falls quickly under random actions
    # after every done the next step starts a new episode: warm-up again for 3 steps
    after_done = torch.nn.functional.pad(done[:, :-1], (1, 0))
    assert (used[after_done] == -1).all()
    # within an episode: -1 during the 3 warm-up steps, then s_0, s_1, ... one a step
    increments = (used[:, 1:] - used[:, :-1])[~after_done[:, 1:]]
    assert ((increments == 0) | (increments == 1)).all()
