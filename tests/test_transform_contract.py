"""TorchRL's transform test contract (its ``TransformBase``: ``test/transforms/
_transforms_common.py``) for every public transform of the library: the observation delay under
each usage rule, the action delay, the arrived-reward stream and DC/AC's state vector.

Env checks (``check_env_specs``): alone, a ``SerialEnv``/``ParallelEnv`` of transformed envs,
and a transformed ``SerialEnv``/``ParallelEnv``. Without an env (alone, in a ``Compose``,
before a module, as a replay buffer's transform, on a stored trajectory): the delay transforms
keep a queue across steps, so they refuse in one line; the stateless ones work or say why.
On an env: what reset and step write, hand-worked on ``StepIndexEnv``; the inverse (what the
base env receives, which it echoes under ``applied_action``); partial resets; and the running
state through ``clone()``, ``state_dict()`` and ``.to()``.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import pytest
import torch
from conftest import TableDelay
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import Compose, ParallelEnv, SerialEnv, Transform, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

import torchrl_delay
import torchrl_delay.transforms
from torchrl_delay import (
    ActionDelay,
    DelayedAction,
    DelayedObservation,
    ObservationDelay,
    TraceDelay,
    UniformDelay,
    conservative_agent,
    latest_agent,
    normal_agent,
)
from torchrl_delay.delays import DelayProcess
from torchrl_delay.testing import StepIndexEnv
from torchrl_delay.transforms import ArrivedReward, DelayedStateVector, SeededTransform, StateLayout

INFO = ("warmup", "used_step", "return", "drawn")  # drawn: the generator shows in the data
NOOP = 0.25  # a warm-up / initial action that is not the zeros of an empty entry
OUTSIDE = "works inside an environment only"


class EpisodeTrace(TraceDelay):
    """A trace that restarts with every episode: each episode's n-th draw is ``delays[n]``, so
    single, batched and re-run environments draw alike."""

    def reset_state(self, state, mask):
        return torch.where(mask, torch.zeros_like(state), state)


def known_delays() -> EpisodeTrace:
    """s_0 arrives at 1, s_1, s_2, s_3 three steps late (at 4, 5, 6), s_n at n for n >= 4."""
    return EpisodeTrace([1, 3, 3, 3] + [0] * 40)


#: the used step u at ticks 0..9 under `known_delays` (-1: nothing usable, the no-op runs)
USED = {
    "conservative": [-1, -1, -1, 0, 1, 2, 3, 4, 5, 6],  # s_{t-3}
    "normal": [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6],  # one new state a step, in order
    "latest": [-1, 0, 0, 0, 4, 5, 6, 7, 8, 9],  # the newest arrived: s_1..s_3 skipped
    "freeze": [-1, 0, -1, -1, 4, 5, 6, 7, 8, 9],  # age > 1 freezes until age 0 again
}
#: the policy's action at step k (`_policy`): 0.01 (k + 1), never the no-op
WANTED = 0.01 * (torch.arange(12, dtype=torch.float32) + 1.0)


def _policy(td: TensorDictBase) -> TensorDictBase:
    """A *test* policy: 0.01 (k + 1) from the true step k (``true_observation`` where the
    observation is delayed)."""
    key = "true_observation" if "true_observation" in td else "observation"
    return td.set("action", 0.01 * (td.get(key) + 1.0))


# --- the transforms, as composed in use --------------------------------------------------------

def _observation(rule: str):
    def build(delay: DelayProcess, seed: int | None = None, noop: float | None = None):
        kwargs = {"seed": seed, "noop_action": noop, "info": list(INFO)}
        if rule == "freeze":
            return [DelayedObservation(delay, "freeze", max_delay=1, **kwargs)]
        agent = {"conservative": conservative_agent, "normal": normal_agent,
                 "latest": latest_agent}[rule]
        return [agent(delay, **kwargs)]
    return build


def _action(delay, seed=None, noop=None):
    return [DelayedAction(delay, seed=seed, initial_action=noop)]


def _arrived(delay, seed=None, noop=None):
    return [*_observation("latest")(delay, seed, noop), ArrivedReward()]


def _vector(delay, seed=None, noop=None):
    return [*_observation("latest")(delay, seed, noop), DelayedStateVector()]


@dataclass(frozen=True)
class Case:
    """One public transform: ``build(delay, seed, noop)`` gives the transforms from the base
    env outwards, the last one under test; ``keeps_queue``: it refuses to run outside an env."""

    build: Callable[..., list[Transform]]
    keeps_queue: bool


CASES = {
    "conservative": Case(_observation("conservative"), True),
    "normal": Case(_observation("normal"), True),
    "latest": Case(_observation("latest"), True),
    "freeze": Case(_observation("freeze"), True),
    "action": Case(_action, True),
    "arrived": Case(_arrived, False),
    "vector": Case(_vector, False),
}
QUEUED = [name for name, case in CASES.items() if case.keeps_queue]
RULES = ("conservative", "normal", "latest", "freeze")

def _env(name: str, delay: DelayProcess | None = None, batch=(), lengths=100, seed=None,
         noop=None) -> TransformedEnv:
    delay = UniformDelay(0, 3) if delay is None else delay
    base = StepIndexEnv(batch_size=batch, episode_length=lengths)
    return TransformedEnv(base, Compose(*CASES[name].build(delay, seed, noop)))


def _worker(name: str, seed: int) -> TransformedEnv:
    """One batched env's worker, its own transforms and seed (picklable for ParallelEnv)."""
    return _env(name, lengths=5 + seed, seed=seed)


def _close(env) -> None:
    with contextlib.suppress(RuntimeError):  # a worker that died already
        env.close()


def _assert_same(a: TensorDictBase, b: TensorDictBase) -> None:
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key


def _ticks(rollout: TensorDictBase, keys) -> TensorDictBase:
    """The entries at ticks 0..T: the first frame's root, then every step's next."""
    return torch.cat([rollout[..., :1].select(*keys), rollout["next"].select(*keys)], dim=-1)


def _undelayed_rollout(steps: int = 6) -> TensorDictBase:
    """A stored trajectory of the undelayed env, as a user would hold one."""
    return StepIndexEnv(episode_length=100).rollout(steps, _policy)


def _offline_data(name: str, steps: int = 6) -> tuple[TensorDictBase, TensorDictBase]:
    """(what the transform under test reads: a rollout of the env without it, what the env
    with it wrote), both under `known_delays`."""
    build = CASES[name].build
    inner = TransformedEnv(StepIndexEnv(episode_length=100),
                           Compose(*build(known_delays())[:-1]))
    outer = _env(name, known_delays())
    return inner.rollout(steps, _policy), outer.rollout(steps, _policy)


def _fresh(name: str) -> Transform:
    return CASES[name].build(known_delays())[-1]


def _refuses_in_one_line(error: pytest.ExceptionInfo, name: str) -> None:
    message = str(error.value)
    assert name in message and "\n" not in message, message


def _refused_or_right(run: Callable[[], TensorDictBase], name: str,
                      check: Callable[[TensorDictBase], None]) -> None:
    """An offline use either raises a one-line error naming ``name`` or gives what ``check``
    wants: never the data silently unchanged."""
    try:
        out = run()
    except Exception as error:  # which error is the transform's choice
        message = str(error)
        assert name in message and "\n" not in message, f"{type(error).__name__}: {message}"
        return
    check(out)


# --- coverage -----------------------------------------------------------------------------------

def test_every_public_transform_is_covered():
    """Every exported Transform subclass (the SeededTransform base aside) has a case here."""
    exported = {getattr(module, name) for module in (torchrl_delay, torchrl_delay.transforms)
                for name in module.__all__}
    transforms = {cls for cls in exported
                  if isinstance(cls, type) and issubclass(cls, Transform)} - {SeededTransform}
    covered = {type(t) for case in CASES.values() for t in case.build(known_delays())}
    assert transforms == covered
    assert ObservationDelay is DelayedObservation and ActionDelay is DelayedAction
    assert {CASES[r].build(known_delays())[0].rule.name for r in RULES} == set(RULES)


# --- env checks ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_single_trans_env_check(name):
    """TransformedEnv(env, transform) passes check_env_specs, unbatched and batched."""
    check_env_specs(_env(name, seed=0))
    check_env_specs(_env(name, batch=(2,), lengths=[3, 5], seed=0))


@pytest.mark.parametrize("name", CASES)
def test_a_fresh_env_resets_before_its_specs_are_read(name):
    """A reset needs no earlier spec read (batched envs' workers reset first), and writes what
    it writes after one."""
    td = _env(name, known_delays()).reset()
    read_first = _env(name, known_delays())
    assert read_first.observation_spec is not None
    _assert_same(td, read_first.reset())


@pytest.mark.parametrize("name", CASES)
def test_serial_trans_env_check(name):
    """SerialEnv(2, lambda: TransformedEnv(env, transform)) passes check_env_specs."""
    env = SerialEnv(2, [partial(_worker, name, 1), partial(_worker, name, 2)])
    try:
        check_env_specs(env)
    finally:
        _close(env)


@pytest.mark.parametrize("name", CASES)
def test_parallel_trans_env_check(name):
    """ParallelEnv(2, lambda: TransformedEnv(env, transform)) passes check_env_specs."""
    env = ParallelEnv(2, [partial(_worker, name, 1), partial(_worker, name, 2)],
                      mp_start_method="fork")
    try:
        check_env_specs(env)
    finally:
        _close(env)


@pytest.mark.parametrize("name", CASES)
def test_trans_serial_env_check(name):
    """TransformedEnv(SerialEnv(2, env), transform) passes check_env_specs."""
    build = CASES[name].build
    env = TransformedEnv(SerialEnv(2, partial(StepIndexEnv, episode_length=5)),
                         Compose(*build(UniformDelay(0, 3), 0)))
    try:
        check_env_specs(env)
    finally:
        _close(env)


@pytest.mark.parametrize("name", CASES)
def test_trans_parallel_env_check(name):
    """TransformedEnv(ParallelEnv(2, env), transform) passes check_env_specs."""
    build = CASES[name].build
    env = TransformedEnv(ParallelEnv(2, partial(StepIndexEnv, episode_length=5),
                                     mp_start_method="fork"),
                         Compose(*build(UniformDelay(0, 3), 0)))
    try:
        check_env_specs(env)
    finally:
        _close(env)


# --- without an env -----------------------------------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_transform_no_env(name):
    """On a lone tensordict: the delay transforms refuse in one line (call, inverse, specs);
    the vector is computed from its inputs; ArrivedReward computes or refuses."""
    inputs, wrote = _offline_data(name)
    transform = _fresh(name)
    cls = type(transform).__name__
    if CASES[name].keeps_queue:
        with pytest.raises(NotImplementedError, match=rf"{OUTSIDE}: TransformedEnv\(env, {cls}"):
            transform(inputs[0].clone())
        with pytest.raises(RuntimeError, match=OUTSIDE) as error:
            transform.inv(inputs[0].clone())
        _refuses_in_one_line(error, cls)
        with pytest.raises(RuntimeError, match=OUTSIDE):
            transform.transform_observation_spec(StepIndexEnv().observation_spec.clone())
    elif name == "vector":
        out = transform(inputs.clone())
        assert torch.equal(out["delayed_state"], wrote["delayed_state"])
    else:
        _refused_or_right(lambda: transform(inputs.clone()), cls, lambda out: torch.testing.
                          assert_close(out["next", "arrived_reward"],
                                       wrote["next", "arrived_reward"]))


@pytest.mark.parametrize("name", CASES)
def test_transform_compose(name):
    """The same inside a Compose."""
    inputs, wrote = _offline_data(name)
    compose = Compose(_fresh(name))
    cls = type(compose[0]).__name__
    if CASES[name].keeps_queue:
        with pytest.raises(NotImplementedError, match=rf"{OUTSIDE}: TransformedEnv\(env, {cls}"):
            compose(inputs[0].clone())
        with pytest.raises(RuntimeError, match=OUTSIDE):
            compose.inv(inputs[0].clone())
    elif name == "vector":
        assert torch.equal(compose(inputs.clone())["delayed_state"], wrote["delayed_state"])
    else:
        _refused_or_right(lambda: compose(inputs.clone()), cls,
                          lambda out: out["next", "arrived_reward"])


@pytest.mark.parametrize("name", CASES)
def test_transform_model(name):
    """Before a module that reads its output: refused at the transform, or the module reads
    the entry it wrote."""
    inputs, wrote = _offline_data(name)
    transform = _fresh(name)
    cls = type(transform).__name__
    out_key = {"action": "pending_actions", "arrived": ("next", "arrived_reward"),
               "vector": "delayed_state"}.get(name, "augmented_state")
    torch.manual_seed(0)
    module = TensorDictModule(torch.nn.LazyLinear(2), in_keys=[out_key], out_keys=["y"])
    model = torch.nn.Sequential(transform, module)
    if CASES[name].keeps_queue:
        with pytest.raises(NotImplementedError, match=OUTSIDE):
            model(inputs.clone())
    elif name == "vector":
        out = model(inputs.clone())
        torch.testing.assert_close(out["y"], module.module(wrote["delayed_state"]))
    else:
        _refused_or_right(lambda: model(inputs.clone()), cls, lambda out: out["y"])


@pytest.mark.parametrize("rbclass", [ReplayBuffer, TensorDictReplayBuffer])
@pytest.mark.parametrize("name", CASES)
def test_transform_rb(name, rbclass):
    """As a replay buffer's transform: the delay transforms refuse at ``extend`` (inverse) and
    at ``sample`` (forward), in one line; the vector is computed on sampling."""
    inputs, wrote = _offline_data(name)
    cls = type(_fresh(name)).__name__
    if CASES[name].keeps_queue:
        buffer = rbclass(storage=LazyTensorStorage(10), transform=_fresh(name))
        with pytest.raises(RuntimeError, match=r"not .* as a replay buffer's transform") as error:
            buffer.extend(inputs.clone())
        _refuses_in_one_line(error, cls)
        buffer = rbclass(storage=LazyTensorStorage(10))
        buffer.extend(inputs.clone())
        buffer.append_transform(_fresh(name))
        with pytest.raises(NotImplementedError, match=OUTSIDE):
            buffer.sample(2)
        return
    buffer = rbclass(storage=LazyTensorStorage(10), transform=_fresh(name))
    if name == "vector":
        buffer.extend(inputs.clone())
        assert torch.equal(buffer[:6]["delayed_state"], wrote["delayed_state"])
    else:
        def run():
            buffer.extend(inputs.clone())
            return buffer[:6]
        _refused_or_right(run, cls, lambda out: torch.testing.assert_close(
            out["next", "arrived_reward"], wrote["next", "arrived_reward"]))


@pytest.mark.parametrize("name", CASES)
def test_a_stored_trajectory_of_the_undelayed_env_is_refused_clearly(name):
    """Feeding a rollout of the undelayed env through the transform (call, or a replay
    buffer's extend) is a clear error, and the user's trajectory is left as it was."""
    stored = _undelayed_rollout()
    before = stored.clone()
    transform = _fresh(name)
    if CASES[name].keeps_queue:
        with pytest.raises(NotImplementedError, match=OUTSIDE):
            transform(stored)
        with pytest.raises(RuntimeError, match=OUTSIDE):
            ReplayBuffer(storage=LazyTensorStorage(10), transform=transform).extend(stored)
    else:  # one line naming the transform or the delayed env's entry it reads, not in here
        missing = "delay_return" if name == "arrived" else "action_history"
        with pytest.raises(Exception) as error:  # pinned by the message below
            transform(stored)
        message = str(error.value)
        assert (missing in message or type(transform).__name__ in message) \
            and "\n" not in message, f"{error.type.__name__}: {message}"
    _assert_same(stored, before)


def test_the_offline_vector_depends_on_its_inputs_only():
    """Offline the vector is a function of its inputs: after data with 3 past actions, data
    with 5 gets its own vector (or a one-line error naming the layout), not the first one's
    one-hot width with its age clamped."""
    def data(length: int) -> TensorDict:
        return TensorDict(observation=torch.zeros(1), action_history=torch.zeros(length, 1),
                          state_age=torch.tensor([length]))
    vector = DelayedStateVector()
    vector(data(3))
    _refused_or_right(lambda: vector(data(5)), "layout", lambda out: torch.testing.assert_close(
        out["delayed_state"], DelayedStateVector()(data(5))["delayed_state"]))


@pytest.mark.parametrize("name", QUEUED)
def test_a_running_transforms_clone_refuses_stored_data(name):
    """A clone of a transform that ran in an env has no env: TorchRL says to clone a transform
    to give it to a replay buffer, and the clone must refuse stored data too, not rewrite it."""
    env = _env(name, known_delays())
    env.rollout(2, _policy)  # mid-episode, inside the warm-up for conservative and freeze
    stored = _undelayed_rollout()
    before = stored.clone()
    buffer = ReplayBuffer(storage=LazyTensorStorage(10), transform=env.transform.clone())
    try:
        with pytest.raises(RuntimeError, match=OUTSIDE):
            buffer.add(stored[2])
        with pytest.raises(RuntimeError, match=OUTSIDE):
            buffer.extend(stored)
        with pytest.raises(RuntimeError, match=OUTSIDE):
            env.transform.clone().inv(stored[2])
    finally:
        _assert_same(stored, before)  # the user's trajectory, untouched


# --- on an env: reset and step ------------------------------------------------------------------

def _executed(used: list[int], noop: float = 0.0) -> torch.Tensor:
    """The action executed at each step: the policy's where a state is usable, else the no-op."""
    return torch.where(torch.tensor(used) < 0, torch.tensor(noop), WANTED[: len(used)])


def _history(actions: torch.Tensor, tick: int, length: int) -> list[float]:
    """The last ``length`` actions before ``tick``, oldest first (zeros before the episode)."""
    return [float(actions[j]) if j >= 0 else 0.0 for j in range(tick - length, tick)]


@pytest.mark.parametrize("rule", RULES)
def test_transform_env_observation_delay(rule):
    """Reset, then each step, writes the used state s_u (u hand-worked), the true state, the
    warm-up flag, the age and the executed actions' history."""
    env = _env(rule, known_delays())
    used = USED[rule][:9]
    td = env.reset()
    assert td["delay_used_step"].item() == used[0] == -1 and td["delay_warmup"].item()
    assert td["true_observation"].item() == 0 and not td["augmented_state"].any()
    rollout = env.rollout(8, _policy, auto_reset=False, tensordict=td)
    keys = ["delay_used_step", "delay_warmup", "observation", "true_observation",
            "action_history", "augmented_state"]
    ticks = _ticks(rollout, [*keys, *(["state_age"] if rule != "conservative" else [])])
    assert ticks["delay_used_step"][:, 0].tolist() == used
    assert ticks["delay_warmup"][:, 0].tolist() == [u < 0 for u in used]
    assert ticks["observation"][:, 0].tolist() == [max(u, 0) for u in used]
    assert ticks["true_observation"][:, 0].tolist() == list(range(9))
    length = 1 if rule == "freeze" else 3
    executed = _executed(used)
    for tick in range(9):
        assert ticks["action_history"][tick, :, 0].tolist() == _history(executed, tick, length)
    if rule != "conservative":
        assert ticks["state_age"][:, 0].tolist() == [t - u if u >= 0 else 0
                                                     for t, u in enumerate(used)]
    else:  # x_t = (s_{t-3}, a_{t-3}, a_{t-2}, a_{t-1})
        assert ticks["augmented_state"][6].tolist() == [3.0, *_history(executed, 6, 3)]


def test_transform_env_action_delay():
    """Reset writes the initial action and no-op pending actions; each step applies the most
    recent arrived action and lists the last three sent."""
    env = _env("action", known_delays())
    td = env.reset()
    assert td["actuator_action"].item() == 0 and not td["pending_actions"].any()
    rollout = env.rollout(8, _policy, auto_reset=False, tensordict=td)
    ticks = _ticks(rollout, ["observation", "pending_actions", "actuator_action"])
    assert ticks["observation"][:, 0].tolist() == list(range(9))  # not delayed
    arrived = torch.tensor(USED["latest"][:8])  # a_0 at 1; a_1..a_3 late; a_4 at 4
    applied = torch.where(arrived < 0, 0.0, WANTED[arrived.clamp(min=0)])
    assert torch.equal(ticks["actuator_action"][1:, 0], applied)
    for tick in range(9):
        assert ticks["pending_actions"][tick, :, 0].tolist() == _history(WANTED, tick, 3)


def test_transform_env_arrived_reward():
    """The rewards arriving with the used states: 0 while s_0's reward stays the newest, all of
    r_0..r_3 at once when s_4 arrives, and the rest with a termination; partial resets keep
    the other environment's running return."""
    env = _env("arrived", known_delays(), batch=(2,), lengths=[3, 100])
    td = env.reset()
    for key in ("arrived_reward", "true_return", "delivered_return"):
        assert not td[key].any(), key
    rollout = env.rollout(8, _policy, auto_reset=False, tensordict=td, break_when_any_done=False)
    arrived = rollout["next", "arrived_reward"][..., 0].tolist()
    # env 0 ends every 3 steps: r_0 + r_1 + r_2 = 3 arrives with the termination
    assert arrived == [[0, 0, 3, 0, 0, 3, 0, 0], [0, 0, 0, 6, 4, 5, 6, 7]]
    assert rollout["next", "true_return"][..., 0].tolist() == [[0, 1, 3, 0, 1, 3, 0, 1],
                                                               [0, 1, 3, 6, 10, 15, 21, 28]]
    # an ended episode's arrived rewards sum to its return
    assert sum(arrived[0][:3]) == rollout["next", "reward"][0, :3].sum()


def test_transform_env_delayed_state_vector():
    """x_t = [s_u | the last 3 executed actions | onehot(t - u)] at reset and every step."""
    env = _env("vector", known_delays())
    td = env.reset()  # before the specs are read: the layout comes from the data
    assert td["delayed_state"].tolist() == [0, 0, 0, 0, 1, 0, 0, 0]  # nothing usable: age 0
    rollout = env.rollout(8, _policy, auto_reset=False, tensordict=td)
    ticks = _ticks(rollout, ["observation", "action_history", "state_age", "delayed_state"])
    onehot = torch.nn.functional.one_hot(ticks["state_age"][:, 0], 4).float()
    assert torch.equal(ticks["delayed_state"], torch.cat(
        [ticks["observation"], ticks["action_history"].flatten(-2), onehot], -1))
    assert ticks["state_age"][:, 0].tolist() == [0, 1, 2, 3, 0, 0, 0, 0, 0]
    assert ticks["delayed_state"][5].tolist() == [5.0, *WANTED[2:5].tolist(), 1, 0, 0, 0]
    assert env.transform[-1].layout == StateLayout(1, 3, 1)


# --- the inverse: what the base env receives ---------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_transform_inverse(name):
    """The base env receives the warm-up action (here 0.25) wherever nothing is usable and the
    policy's action otherwise; under the action delay, the most recent arrived action. The
    data keeps the executed action (observation delay) or the sent one (action delay)."""
    env = _env(name, known_delays(), noop=NOOP)
    rollout = env.rollout(8, _policy)
    received = rollout["next", "applied_action"][:, 0]
    if name == "action":
        arrived = torch.tensor(USED["latest"][:8])
        expected = torch.where(arrived < 0, NOOP, WANTED[arrived.clamp(min=0)])
        assert torch.equal(rollout["action"][:, 0], WANTED[:8])  # what the policy sent
        assert torch.equal(rollout["next", "actuator_action"][:, 0], expected)
    else:  # the latest rule's warm-up under ArrivedReward and the vector, which invert nothing
        expected = _executed(USED[name if name in RULES else "latest"][:8], NOOP)
        assert torch.equal(rollout["action"][:, 0], expected)
    assert torch.equal(received, expected)
    transform = _fresh(name)
    assert transform.invertible == CASES[name].keeps_queue
    if not CASES[name].keeps_queue:
        td = rollout[0].clone()
        assert torch.equal(transform.inv(td.clone())["action"], td["action"])


# --- partial resets -----------------------------------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_partial_resets_match_each_environment_alone(name):
    """Environments that end at different steps (TorchRL resets them with a ``_reset`` mask)
    give, entry by entry, what each gives alone (per-environment delay tables)."""
    lengths = [3, 5]
    table = [[(3 * i + n) % 4 for n in range(60)] for i in range(2)]
    build = CASES[name].build
    batched = TransformedEnv(StepIndexEnv(batch_size=(2,), episode_length=lengths),
                             Compose(*build(TableDelay(table, max_delay=3))))
    together = batched.rollout(12, _policy, break_when_any_done=False)
    assert together["next", "done"][..., 0].sum(-1).tolist() == [4, 2]
    for i, length in enumerate(lengths):
        alone = TransformedEnv(StepIndexEnv(episode_length=length),
                               Compose(*build(TableDelay([table[i]], max_delay=3))))
        _assert_same(together[i], alone.rollout(12, _policy, break_when_any_done=False))


@pytest.mark.parametrize("name", CASES)
def test_a_reset_mask_restarts_only_the_masked_environment(name):
    """``env.reset`` with ``_reset`` = [True, False] mid-episode: environment 0 starts over (as
    a fresh env), environment 1 goes on as if nothing happened."""
    env, twin = (_env(name, known_delays(), batch=(2,)) for _ in range(2))
    uninterrupted = twin.rollout(8, _policy)
    first = env.rollout(4, _policy)
    td = step_mdp(first[..., -1])
    td["_reset"] = torch.tensor([[True], [False]])
    second = env.rollout(4, _policy, auto_reset=False, tensordict=env.reset(td))
    _assert_same(second[0], uninterrupted[0, :4])
    _assert_same(second[1], uninterrupted[1, 4:])


# --- running state: clone, state_dict, .to ------------------------------------------------------

def _mid_episode(name: str, seed: int = 5):
    """Two identical envs (random delays, seeded) rolled 4 steps: (env, twin, where it is)."""
    env, twin = (_env(name, batch=(2,), lengths=[6, 100], seed=seed) for _ in range(2))
    prefix = env.rollout(4, _policy)
    _assert_same(prefix, twin.rollout(4, _policy))
    return env, twin, step_mdp(prefix[..., -1])


def _continue(env: TransformedEnv, start: TensorDictBase) -> TensorDictBase:
    return env.rollout(5, _policy, auto_reset=False, tensordict=start.clone(),
                       break_when_any_done=False)


def _beside(env: TransformedEnv, transform: Transform) -> TransformedEnv:
    """``transform`` on a new base env at ``env``'s base env's step."""
    base = StepIndexEnv(batch_size=(2,), episode_length=[6, 100])
    base.step_index = env.base_env.step_index.clone()
    return TransformedEnv(base, transform)


@pytest.mark.parametrize("name", CASES)
def test_a_clone_mid_episode_is_an_independent_copy(name):
    """The clone goes on exactly as the original would, and rolling it out leaves the
    original's queue and generator where they were."""
    env, twin, start = _mid_episode(name)
    clone = _beside(env, env.transform.clone())
    expected = _continue(twin, start)
    _assert_same(_continue(clone, start), expected)
    _assert_same(_continue(env, start), expected)


@pytest.mark.parametrize("name", CASES)
def test_a_state_dict_round_trip_continues_the_episode(name):
    """``state_dict()``, saved and loaded with ``weights_only=True``, puts a running transform
    of another seed back on the saved queue, counters and generator."""
    env, twin, start = _mid_episode(name)
    buffer = io.BytesIO()
    torch.save(env.transform.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    resumed = _beside(env, Compose(*CASES[name].build(UniformDelay(0, 3), 99)))
    resumed.rollout(2, _policy)  # its own queue, elsewhere
    resumed.base_env.step_index = env.base_env.step_index.clone()
    resumed.transform.load_state_dict(state)
    _assert_same(_continue(resumed, start), _continue(twin, start))


@pytest.mark.parametrize("name", CASES)
def test_to_cpu_mid_episode_changes_nothing(name):
    """``env.to("cpu")`` and ``transform.to("cpu")`` keep the running state: the episode goes
    on as the twin's."""
    env, twin, start = _mid_episode(name)
    assert env.to("cpu") is env and env.transform.to(torch.device("cpu")) is env.transform
    _assert_same(_continue(env, start), _continue(twin, start))
