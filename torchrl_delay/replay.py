"""Causal replay: a learner never samples a transition before the agent could have seen it.

Under observation delays bounded by Δmax, the transition (s_k, a_k, r_k, s_{k+1}) is only
known to the agent once s_{k+1} has arrived, which is certain by step k + 1 + Δmax (the
conservative agent uses s_{k+1} exactly then). Writing it to the replay buffer at step k,
as a collector would, lets the learner train on the future.
[`CausalWriter`][torchrl_delay.replay.CausalWriter] sits between the collector and a TorchRL replay
buffer and holds each transition back until Δmax later transitions of the same environment have been
collected, or its episode has ended (then everything pending of that episode is released, as the
agent sees all of it at the end). Transitions whose augmented state is a warm-up one (t < Δ, flagged
by ``delay_warmup``) are released but not written: x_t does not exist yet.

A training segment that stops mid-episode cuts its episodes: ``extend(batch, cut=True)``
(or [`CausalWriter.flush`][torchrl_delay.replay.CausalWriter.flush] after the last ``extend``) marks
the last transition of every environment as a truncation (``("next", "truncated")``
and the done key true, ``("next", "terminated")`` untouched), so the stored data says the
episode ended there: a slice sampler splitting on done never joins it to the next
segment's first episode, and a learner still bootstraps through it.

It keeps three running counts, ``collected = written + excluded + pending``, over any
sequence of batches, episode ends and resets. Everything is vectorised over the
environments and the time dimension; the pending transitions are a (N, Δmax) tensordict.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer

from torchrl_delay.delays import check_non_negative_int

__all__ = ["CausalWriter"]


class CausalWriter:
    """Writes collector batches into ``buffer`` once the agent could have observed them.

    Args:
        buffer: any TorchRL replay buffer with ``extend`` (e.g. ``TensorDictReplayBuffer``).
        delay: Δmax, the bound on the observation delay (0: write at once).
        keys: the entries to keep (e.g. the loss module's ``in_keys``); ``None`` keeps all.
        warmup_key: the flag of warm-up steps; those transitions are counted in
            ``excluded``. A batch without it has no warm-up step.
        done_key: where the episode end of a transition is (``("next", "done")``).
        truncated_key: where a cut marks its truncation (``("next", "truncated")``); kept
            beside ``keys`` when the batches have it.

    Batches have the collector's layout: any environment batch dims, then time last.

    Examples:
        Under a constant delay of 2, the last 2 transitions of a batch wait for the next
        batch (or a flush), and the 2 warm-up transitions are never written:

        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import CausalWriter, constant_delay_agent
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = TransformedEnv(StepIndexEnv(), constant_delay_agent(2))
        >>> buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> writer = CausalWriter(buffer, delay=2)
        >>> writer.extend(env.rollout(5))  # steps 0 to 4: writes step 2 only
        1
        >>> writer.counts()
        {'collected': 5, 'written': 1, 'excluded': 2, 'pending': 2}
        >>> writer.flush()  # collection stops: steps 3 and 4, the last one as a truncation
        2
        >>> writer.counts()
        {'collected': 5, 'written': 3, 'excluded': 2, 'pending': 0}
        >>> sorted(buffer[:]["true_observation"].flatten().tolist())
        [2.0, 3.0, 4.0]
    """

    def __init__(
        self,
        buffer: ReplayBuffer,
        delay: int,
        keys: Sequence[NestedKey] | None = None,
        warmup_key: NestedKey = "delay_warmup",
        done_key: NestedKey = ("next", "done"),
        truncated_key: NestedKey = ("next", "truncated"),
    ) -> None:
        self.buffer = buffer
        self.delay = check_non_negative_int(delay, "delay")
        self.keys = None if keys is None else list(dict.fromkeys([*keys, done_key,
                                                                  truncated_key]))
        self.warmup_key, self.done_key, self.truncated_key = warmup_key, done_key, truncated_key
        self.collected = self.written = self.excluded = 0
        self._pending: TensorDictBase | None = None  # (N, Δ), right-aligned
        self._pending_valid: torch.Tensor | None = None  # (N, Δ) bool, a suffix per row

    @property
    def pending(self) -> int:
        """Transitions collected but not yet observable (at most Δmax per environment)."""
        return 0 if self._pending_valid is None else int(self._pending_valid.sum())

    def extend(self, batch: TensorDictBase, cut: bool = False) -> int:
        """Takes one collector batch; writes what has become observable; returns how many.

        ``cut=True``: the episodes stop after this batch (the last of a segment); each
        environment's last transition is stored as a truncation and everything is released.
        """
        if batch.ndim == 0 or batch.batch_size.numel() == 0:
            raise ValueError("batch: a non-empty collector batch with a time dimension (last) "
                             f"is expected; got batch size {tuple(batch.batch_size)}")
        if self.keys is not None and self._pending is None:
            missing = [key for key in self.keys if key not in batch.keys(True)
                       and key != self.truncated_key]
            if missing:
                raise ValueError(f"keys: {missing} are not in the batch; its entries: "
                                 f"{sorted(k for k in batch.keys() if k != 'next')}")  # noqa: SIM118
        steps = batch.shape[-1]
        flat = batch.reshape(-1, steps)
        if self.keys is not None:
            flat = flat.select(*self.keys, self.warmup_key, strict=False)
        if cut:
            flat = self._mark_cut(flat)
        self.collected += flat.numel()
        if self._pending is None:
            self._init_pending(flat)
        elif self._pending.shape[0] != flat.shape[0]:
            raise ValueError(
                f"batch: {flat.shape[0]} environments, but earlier batches had "
                f"{self._pending.shape[0]}; use one CausalWriter per collector"
            )
        rows = torch.cat([self._pending, flat], dim=1)
        valid = torch.cat([self._pending_valid,
                           torch.ones(flat.shape, dtype=torch.bool, device=flat.device)], 1)
        release = self._release_mask(rows, valid)
        self._keep_pending(rows, valid & ~release)
        return self._write(rows, release)

    def _mark_cut(self, flat: TensorDictBase) -> TensorDictBase:
        """A copy of ``flat`` (N, T) whose last transitions are truncations, unless ended."""
        done = flat.get(self.done_key)
        last = torch.zeros(flat.shape, dtype=torch.bool, device=done.device)
        last[:, -1] = True
        last = last.reshape(done.shape) & ~done
        flat = flat.clone(recurse=False)
        flat.set(self.done_key, done | last)
        if self.truncated_key in flat.keys(True):
            flat.set(self.truncated_key, flat.get(self.truncated_key) | last)
        return flat

    def flush(self) -> int:
        """Releases everything pending and cuts the episodes there: each environment's last
        pending transition is stored as a truncation (unless its episode ended), as
        ``extend(last_batch, cut=True)`` stores it. Call it when collection stops mid-episode
        and the next data starts new episodes."""
        if self._pending is None or self.delay == 0:
            return 0  # Δ = 0 keeps nothing pending
        release = self._pending_valid.clone()
        self._pending_valid.zero_()
        return self._write(self._mark_cut(self._pending), release)

    def _init_pending(self, flat: TensorDictBase) -> None:
        envs = flat.shape[0]
        self._pending = flat[:, :1].expand(envs, self.delay).clone().zero_()
        self._pending_valid = torch.zeros(envs, self.delay, dtype=torch.bool, device=flat.device)

    def _release_mask(self, rows: TensorDictBase, valid: torch.Tensor) -> torch.Tensor:
        """A transition is out once Δ later ones of its env exist, or its episode ended."""
        length = rows.shape[1]
        position = torch.arange(length, device=valid.device)
        done = rows.get(self.done_key).reshape(rows.shape[0], length, -1).any(-1) & valid
        last_done = torch.where(done, position, -1).amax(1, keepdim=True)
        return valid & ((position < length - self.delay) | (position <= last_done))

    def _keep_pending(self, rows: TensorDictBase, still_pending: torch.Tensor) -> None:
        if self.delay == 0:
            return
        # not-released transitions are a suffix after the last episode end, so the last Δ
        # slots hold them all, right-aligned
        self._pending = rows[:, -self.delay :].clone()
        self._pending_valid = still_pending[:, -self.delay :].clone()

    def _write(self, rows: TensorDictBase, release: torch.Tensor) -> int:
        if self.warmup_key in rows.keys(True):
            warmup = rows.get(self.warmup_key).reshape(release.shape)
            self.excluded += int((release & warmup).sum())
            release = release & ~warmup
            rows = rows.exclude(self.warmup_key)
        count = int(release.sum())
        if count:
            self.buffer.extend(rows[release])
        self.written += count
        return count

    def counts(self) -> dict[str, int]:
        """collected, written, excluded and pending; the first is the sum of the others."""
        return {"collected": self.collected, "written": self.written,
                "excluded": self.excluded, "pending": self.pending}

    def state_dict(self) -> dict[str, Any]:
        """The counters and the pending transitions (the buffer saves itself)."""
        return {
            "counts": self.counts(),
            "pending": None if self._pending is None else self._pending.to_dict(),
            "pending_valid": self._pending_valid,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        counts = state["counts"]
        self.collected, self.written = counts["collected"], counts["written"]
        self.excluded = counts["excluded"]
        valid = state["pending_valid"]
        if state["pending"] is None:
            self._pending = self._pending_valid = None
        else:
            self._pending = TensorDict(state["pending"], batch_size=valid.shape,
                                       device=valid.device)
            self._pending_valid = valid
