"""CausalWriter: no transition is written before the agent could observe it; counts add up."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tests.conftest import examples
from torchrl_delay import conservative_agent
from torchrl_delay.delays import UniformDelay
from torchrl_delay.replay import CausalWriter
from torchrl_delay.testing import StepIndexEnv


def _buffer(size: int = 10_000) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(size))


class _Stream:
    """Synthetic collector batches: per env a global frame index, its episode and warm-up."""

    def __init__(self, lengths: list[list[int]], warmup: int) -> None:
        self.frames = []
        for env_lengths in lengths:
            rows = []
            for episode, length in enumerate(env_lengths):
                rows += [(episode, k, k == length - 1, k < warmup) for k in range(length)]
            self.frames.append(rows)
        self.cursor = 0

    def batch(self, steps: int) -> TensorDict:
        rows = [env[self.cursor : self.cursor + steps] for env in self.frames]
        start = self.cursor
        self.cursor += steps
        def column(i, dtype):
            return torch.tensor([[r[i] for r in env] for env in rows], dtype=dtype)
        n = len(rows)
        frame = torch.arange(start, start + steps).expand(n, steps)
        return TensorDict(
            {
                "frame": frame.clone(),
                "env": torch.arange(n).unsqueeze(-1).expand(n, steps).clone(),
                "delay_warmup": column(3, torch.bool).unsqueeze(-1),
                "next": {"done": column(2, torch.bool).unsqueeze(-1)},
            },
            [n, steps],
        )

    def observable(self, delay: int) -> set[tuple[int, int]]:
        """(env, frame) of every transition the agent has observed after ``cursor`` frames."""
        seen = set()
        for env, rows in enumerate(self.frames):
            collected = rows[: self.cursor]
            for frame, (episode, _, _, warm) in enumerate(collected):
                ended = any(r[0] == episode and r[2] for r in collected[frame:])
                if (frame + delay < self.cursor or ended) and not warm:
                    seen.add((env, frame))
        return seen


@settings(max_examples=examples(60), deadline=None)
@given(
    delay=st.integers(0, 6),
    envs=st.integers(1, 4),
    steps=st.integers(1, 9),
    batches=st.integers(1, 8),
    warmup=st.integers(0, 3),
    data=st.data(),
)
def test_writes_exactly_what_has_become_observable(delay, envs, steps, batches, warmup, data):
    total = steps * batches
    lengths = []
    for _ in range(envs):
        env_lengths = []
        while sum(env_lengths) < total:
            env_lengths.append(data.draw(st.integers(1, 12)))
        lengths.append(env_lengths)
    stream = _Stream(lengths, warmup=min(warmup, delay))
    buffer = _buffer()
    writer = CausalWriter(buffer, delay)
    for _ in range(batches):
        writer.extend(stream.batch(steps))
        stored = buffer[: len(buffer)] if len(buffer) else None
        written = set() if stored is None else set(
            zip(stored["env"].tolist(), stored["frame"].tolist(), strict=True))
        assert written == stream.observable(delay)
        counts = writer.counts()
        assert counts["collected"] == counts["written"] + counts["excluded"] + counts["pending"]
        assert counts["written"] == len(buffer) and counts["pending"] <= envs * delay
    writer.flush()
    assert writer.pending == 0
    assert writer.collected == writer.written + writer.excluded == envs * total


def test_hand_worked_delay_two():
    """One env, Δ = 2, episodes of 5 then 3; batches of 2 frames."""
    stream = _Stream([[5, 3]], warmup=1)
    buffer = _buffer()
    writer = CausalWriter(buffer, 2)
    history = []
    for _ in range(4):
        writer.extend(stream.batch(2))
        history.append(sorted(buffer[: len(buffer)]["frame"].tolist()) if len(buffer) else [])
    # after 2 frames: nothing (frame 0 is warm-up, frame 1 needs 2 successors);
    # after 4: frame 1; after 6: the first episode (frames 0-4) is over, frame 0 excluded;
    # after 8: the second episode (5-7) is over, frame 5 excluded.
    assert history == [[], [1], [1, 2, 3, 4], [1, 2, 3, 4, 6, 7]]
    assert writer.counts() == {"collected": 8, "written": 6, "excluded": 2, "pending": 0}


def test_state_dict_round_trip_keeps_pending_and_counts():
    stream = _Stream([[20], [20]], warmup=0)
    a, b = CausalWriter(_buffer(), 3), CausalWriter(_buffer(), 3)
    a.extend(stream.batch(4))
    b.load_state_dict(a.state_dict())
    assert b.counts() == a.counts() and b.pending == 6
    batch = stream.batch(4)
    assert a.extend(batch.clone()) == b.extend(batch.clone()) == 8
    assert sorted(b.buffer[:]["frame"].tolist()) == sorted(a.buffer[:]["frame"][-8:].tolist())


def test_with_the_collector_and_the_instrumented_env():
    """Each written s_k has s_{k+1} observable: k + 1 + Δ <= the env's step count."""
    from torchrl.collectors import Collector
    from torchrl.envs import TransformedEnv

    from tests.conftest import step_policy

    delta = 3
    env = TransformedEnv(
        StepIndexEnv(batch_size=(2,), episode_length=[5, 9]),
        conservative_agent(UniformDelay(0, delta), seed=0),
    )
    buffer = _buffer()
    writer = CausalWriter(buffer, delta)
    collector = Collector(env, step_policy, frames_per_batch=14, total_frames=70)
    try:
        for batch_index, batch in enumerate(collector):
            writer.extend(batch)
            frames_per_env = 7 * (batch_index + 1)
            data = buffer[: len(buffer)]
            step = data["true_observation"][:, 0].long()
            # episodes restart, so compare with the per-env frame of the written transition
            assert (step + 1 <= frames_per_env).all()
            assert "delay_warmup" not in data  # the flag is consumed, warm-up rows dropped
            counts = writer.counts()
            assert counts["collected"] == 14 * (batch_index + 1)
            assert counts["collected"] == counts["written"] + counts["excluded"] + counts["pending"]
    finally:
        collector.shutdown()
    # warm-up steps (t < Δ) are excluded: 3 per episode start
    assert writer.excluded > 0
    data = buffer[: len(buffer)]
    assert (data["true_observation"][:, 0] >= delta).all()
    # the learner is told only actions that happened: each stored action is the one the env
    # executed (warm-up rows, whose stored action is the policy's and not the executed no-op,
    # never reach the buffer)
    assert torch.equal(data["action"], data["next", "applied_action"])
    assert (data["action"] != 0).all()  # the policy's, not the no-op


def test_a_cut_stores_the_last_transitions_as_truncations_and_leaves_the_batch_alone():
    stream = _Stream([[3, 20], [20]], warmup=0)
    batch = stream.batch(5)
    batch["next", "truncated"] = torch.zeros(2, 5, 1, dtype=torch.bool)
    batch["next", "terminated"] = batch["next", "done"].clone()
    buffer = _buffer()
    writer = CausalWriter(buffer, delay=3)
    writer.extend(batch, cut=True)
    assert writer.pending == 0 and len(buffer) == 10  # a cut releases everything
    stored = buffer[:]
    last = stored["frame"] == 4
    assert stored["next", "truncated"][last].all() and stored["next", "done"][last].all()
    assert not stored["next", "terminated"][last].any()
    assert not stored["next", "truncated"][~last].any()
    assert stored["next", "done"][~last].sum() == 1  # env 0's own episode end at frame 2
    assert not batch["next", "done"][:, -1].any() and not batch["next", "truncated"].any()


def test_a_cut_keeps_an_episode_end_that_is_already_there():
    stream = _Stream([[5]], warmup=0)
    batch = stream.batch(5)
    batch["next", "truncated"] = torch.zeros(1, 5, 1, dtype=torch.bool)
    buffer = _buffer()
    CausalWriter(buffer, delay=0).extend(batch, cut=True)
    assert buffer[:]["next", "done"][-1].all() and not buffer[:]["next", "truncated"].any()
