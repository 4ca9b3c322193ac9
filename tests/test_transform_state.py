"""The delay transforms' running state travels: clone, state_dict round trips, ``.to``,
and the train loop's checkpoint (counters after a resume equal an uninterrupted run's)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.data import Composite
from torchrl.envs import TransformedEnv

from torchrl_delay import DelayedAction, DelayedObservation, UniformDelay
from torchrl_delay.testing import StepIndexEnv
from torchrl_delay.training import train

ROOT = Path(__file__).resolve().parents[1]
B = 3


def _observation_delay(rule: str = "latest") -> DelayedObservation:
    kwargs = {"max_delay": 2} if rule == "freeze" else {}
    return DelayedObservation(UniformDelay(0, 4), rule, info="all", seed=7, **kwargs)


def _env(transform, length=(9, 13, 100)) -> TransformedEnv:
    return TransformedEnv(StepIndexEnv(batch_size=(B,), episode_length=list(length)), transform)


def _policy(td):
    td["action"] = torch.rand(*td.batch_size, 1) * 2 - 1
    return td


def _rollout(env: TransformedEnv, steps: int, seed: int = 0):
    torch.manual_seed(seed)
    return env.rollout(steps, _policy, break_when_any_done=False)


def _counters(transform: DelayedObservation) -> dict[str, torch.Tensor]:
    return {name: getattr(transform, name).clone() for name in
            ("late_states", "skipped_states", "frozen_steps", "unused_at_episode_end")}


def _assert_same(a, b) -> None:
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert torch.equal(a[key], b[key]), key


@pytest.mark.parametrize("rule", ["latest", "freeze", "normal"])
def test_a_clone_is_independent_of_its_original(rule):
    original, twin = _observation_delay(rule), _observation_delay(rule)
    env, twin_env = _env(original), _env(twin)
    _rollout(env, 11)
    _rollout(twin_env, 11)
    clone = original.clone()
    assert clone._queue is not original._queue and clone._generator is not original._generator
    assert clone._queue.generator is clone._generator
    before = _counters(original)
    _rollout(_env(clone), 17, seed=3)  # the clone's own env and actions
    assert clone._queue.tick == original._queue.tick + 17  # one tick a step
    for name, value in before.items():
        assert torch.equal(getattr(original, name), value), name
    # the original goes on exactly as a transform that was never cloned
    _assert_same(_rollout(env, 8, seed=4), _rollout(twin_env, 8, seed=4))


@pytest.mark.parametrize("rule", ["latest", "freeze", "conservative"])
def test_a_state_dict_loaded_before_the_first_reset_continues_the_saved_queue(rule):
    saved_from = _observation_delay(rule)
    env = _env(saved_from)
    _rollout(env, 11)
    state = saved_from.state_dict()
    fresh = _observation_delay(rule)
    fresh.load_state_dict(state)
    restored_env = _env(fresh)
    # both reset at the same tick of the same queue: the same outputs and counters after
    ours, theirs = _rollout(env, 15, seed=5), _rollout(restored_env, 15, seed=5)
    _assert_same(ours, theirs)
    for name, value in _counters(saved_from).items():
        assert torch.equal(getattr(fresh, name), value), name
    assert int(saved_from.unused_at_episode_end.sum()) > 0  # the cut episode was counted


def test_a_state_dict_round_trip_restores_the_queue_of_a_running_transform():
    source, target = _observation_delay(), _observation_delay()
    _rollout(_env(source), 11)
    _rollout(_env(target), 4, seed=9)  # somewhere else entirely
    state = source.state_dict()
    target.load_state_dict(state)
    again = target.state_dict()["_extra_state"]
    saved = state["_extra_state"]
    assert again["queue"].keys() == saved["queue"].keys()
    for name, value in saved["queue"].items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(again["queue"][name], value), name
        elif not isinstance(value, list | dict):
            assert again["queue"][name] == value, name
    assert torch.equal(again["generator"], saved["generator"])
    # the saved state is a copy: the source stepping on does not change it
    _rollout(_env(source), 3)
    assert source.state_dict()["_extra_state"]["queue"]["tick"] != saved["queue"]["tick"]


def test_a_queue_of_another_batch_is_refused_naming_the_sizes():
    source = _observation_delay()
    _rollout(_env(source), 3)
    other = _observation_delay()
    TransformedEnv(StepIndexEnv(batch_size=(2,)), other).reset()
    with pytest.raises(ValueError, match=r"a queue of 3 environments .* into one of 2"):
        other.load_state_dict(source.state_dict())


def test_action_delay_state_travels_too():
    # another seed: the loaded generator state replaces it
    source, fresh = DelayedAction(UniformDelay(0, 3), seed=2), DelayedAction(UniformDelay(0, 3),
                                                                            seed=5)
    env = _env(source)
    _rollout(env, 6)
    fresh.load_state_dict(source.state_dict())
    clone = source.clone()
    _rollout(_env(clone), 5, seed=1)
    _assert_same(_rollout(env, 9, seed=4), _rollout(_env(fresh), 9, seed=4))


def test_to_moves_every_tensor_of_the_running_state():
    """``.to`` runs the running state through ``fn`` (here a copy, on the CPU path)."""
    transform = _observation_delay("freeze")
    env = _env(transform)
    _rollout(env, 6)
    twin = _observation_delay("freeze")
    twin_env = _env(twin)
    _rollout(twin_env, 6)
    rings = [transform._queue.arrival, *transform._queue.states, transform.rule._frozen]
    transform._apply(lambda t: t.clone())
    moved = [transform._queue.arrival, *transform._queue.states, transform.rule._frozen]
    assert all(a.data_ptr() != b.data_ptr() for a, b in zip(rings, moved, strict=True))
    _assert_same(_rollout(env, 7, seed=2), _rollout(twin_env, 7, seed=2))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_to_cuda_moves_the_queue_and_the_generator():
    transform = _observation_delay()
    _rollout(_env(transform), 4)
    transform.to("cuda")
    assert transform._queue.arrival.is_cuda and transform._generator.device.type == "cuda"
    assert all(ring.is_cuda for ring in transform._queue.states)


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)


@pytest.mark.parametrize(("algo", "counter"), [("freeze_bpql", "frozen_steps"),
                                               ("state_augmentation_mlp", "skipped_states")])
def test_a_resumed_run_counts_the_delay_events_of_an_uninterrupted_one(algo, counter, tmp_path):
    tiny = [f"algo={algo}", "delay.low=0", "frames_per_batch=50", "init_random_frames=50",
            "update_after=50", "batch_size=16", "hidden=[8]", "eval_every=100",
            "eval_episodes=1", "checkpoint_every=100", "env.max_episode_steps=40",
            "logger=none", "progress=false", "seed=2"]
    whole = train(_cfg(f"run_dir={tmp_path / 'whole'}", "total_frames=300", *tiny))
    part = tmp_path / "part"
    train(_cfg(f"run_dir={part}", "total_frames=200", *tiny))
    (part / "summary.json").unlink()  # as if killed after its checkpoint at 200 frames
    resumed = train(_cfg(f"run_dir={part}", "total_frames=300", *tiny))
    assert whole[counter] > 0  # the count the resume must carry over
    for name in ("late_states", "skipped_states", "frozen_steps"):
        assert resumed.get(name) == whole.get(name), name
    assert resumed["replay"] == whole["replay"]


class _GroupedDoneEnv(StepIndexEnv):
    """StepIndexEnv with its episode ends under ``("episode", ...)``: reset key
    ``("episode", "_reset")``, done key ``("episode", "done")``."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        flat = self.full_done_spec
        self.full_done_spec = Composite(episode=flat.clone(), shape=self.batch_size)

    def _observe(self, applied_action):
        out = super()._observe(applied_action)
        ends = out.select("done", "terminated", "truncated")
        return out.exclude("done", "terminated", "truncated").set("episode", ends)

    def _reset(self, tensordict=None, **kwargs):
        if tensordict is not None and ("episode", "_reset") in tensordict.keys(True):
            tensordict = tensordict.clone(False).set("_reset", tensordict["episode", "_reset"])
        return super()._reset(tensordict, **kwargs)


def test_done_and_reset_keys_are_read_from_the_parent_env():
    """The same episodes, with the episode ends under another name: the same outputs, and
    the partial resets the grouped reset key asks for."""
    lengths = [3, 100, 5]
    flat_t, grouped_t = _observation_delay(), _observation_delay()
    flat = TransformedEnv(StepIndexEnv(batch_size=(B,), episode_length=lengths), flat_t)
    grouped = TransformedEnv(_GroupedDoneEnv(batch_size=(B,), episode_length=lengths),
                             grouped_t)
    assert grouped.reset_keys == [("episode", "_reset")]
    a, b = _rollout(flat, 12, seed=1), _rollout(grouped, 12, seed=1)
    for key in ("observation", "delay_done", "delay_used_step", "state_age", "augmented_state"):
        assert torch.equal(a["next", key], b["next", key]), key
    assert torch.equal(a["next", "done"], b["next", "episode", "done"])
    assert bool(grouped_t._queue.dones.any())  # the terminal states' flags were recorded
    assert torch.equal(flat_t.unused_at_episode_end, grouped_t.unused_at_episode_end)
