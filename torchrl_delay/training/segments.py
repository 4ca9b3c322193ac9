"""Segments: what advances runs from one checkpoint to the next.

Each segment starts its collector from seeds derived from (seed, segment index), stores
every collected batch causally, updates, evaluates when due and logs.
[`run_segment`][torchrl_delay.training.segments.run_segment] advances one run, or several seeds of
one experiment in lockstep; their update is the one
[`update_for`][torchrl_delay.training.updates.update_for] picks from the agent's declarations (its
seed stack: one batched forward, backward, Adam step and soft update for all; or the learner's own
losses, one run). Each run's draws come from its own RNG stream
([`Run.own_rng`][torchrl_delay.training.run.Run.own_rng]), so a run takes the same path alone or
beside others.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.envs import ExplorationType
from torchrl.record.loggers import CSVLogger

from torchrl_delay.training.builders import seed_env
from torchrl_delay.training.checkpoint import atomic_write_json
from torchrl_delay.training.config import ConfigError
from torchrl_delay.training.run import Run, derived_seed, evaluate_episodes
from torchrl_delay.training.run_folder import csv_log_name
from torchrl_delay.training.updates import update_for

__all__ = ["after_batch", "end_of_batch", "run_segment", "segment_frames", "start_collector"]


def show_progress(progress, run: Run, frames: int) -> None:
    """Advances a progress bar by ``frames``, with the run's last evaluation beside it."""
    progress.update(frames)
    if run.evaluations:
        progress.set_postfix(eval_return=f"{run.evaluations[-1]['mean']:.1f}",
                             refresh=False)  # printed at the next update


def segment_frames(run: Run) -> int:
    """The frames of the run's next segment (up to the next checkpoint)."""
    return min(run.train.checkpoint_every, run.train.total_frames - run.frames)


def start_collector(run: Run) -> Collector:
    """The segment's collector, from the seeds derived from (seed, segment index)."""
    train = run.train
    index = run.frames // train.checkpoint_every
    torch.manual_seed(derived_seed(run.seed, "segment", index))
    seed_env(run.env, derived_seed(run.seed, "env", index))
    random_frames = max(0, train.init_random_frames - run.frames)
    run.segment_end = run.frames + segment_frames(run)
    return Collector(
        run.env, run.policy, frames_per_batch=train.frames_per_batch,
        total_frames=segment_frames(run), init_random_frames=random_frames,
        exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False,
    )


def after_batch(run: Run, batch) -> bool:
    """Stores a collected batch and counts it; whether the run updates now."""
    train = run.train
    run.writer.extend(batch, cut=run.frames + batch.numel() >= run.segment_end)
    run.frames += batch.numel()
    run.episodes += int(batch["next", "done"].sum())
    return bool(run.loss is not None and run.frames >= train.update_after
                and len(run.buffer) >= train.batch_size and train.utd_ratio)


def end_of_batch(run: Run, logger, metrics: dict[str, float]) -> None:
    """Evaluates when due and logs the batch's metrics."""
    if run.frames % run.train.eval_every == 0:
        metrics.update(_evaluate(run))
    if logger is not None and metrics:
        if isinstance(logger, CSVLogger):  # the files it is about to write are the run's
            run.files.claim(csv_log_name(name) for name in metrics)
        for name, value in metrics.items():
            logger.log_scalar(name, value, step=run.frames)


def _evaluate(run: Run) -> dict[str, float]:
    episodes = evaluate_episodes(run.eval_env, run.policy, run.train.eval_episodes,
                                 derived_seed(run.seed, "eval", run.frames),
                                 run.train.env.max_episode_steps)
    returns, lengths = [ret for ret, _ in episodes], [steps for _, steps in episodes]
    mean = sum(returns) / len(returns)
    std = (sum((r - mean) ** 2 for r in returns) / len(returns)) ** 0.5
    wall_clock = run.wall_clock + time.perf_counter() - run.segment_start
    run.evaluations.append({"frames": run.frames, "mean": mean, "std": std, "returns": returns,
                            "lengths": lengths, "updates": run.updates, "wall_clock": wall_clock})
    run.files.claim(["evaluations.json"])
    atomic_write_json(run.evaluations, run.run_dir / "evaluations.json")
    return {"eval/return": mean, "eval/return_std": std}


def run_segment(runs: Sequence[Run], loggers: Mapping[int, Any], progress=None) -> None:
    """One segment of every run in ``runs`` (one experiment's seeds, all at the same frame
    count), in lockstep, with one update for all (``loggers``: by ``id(run)``; ``progress``: a
    bar advanced batch by batch, for the first run)."""
    train = runs[0].train
    for run in runs:
        if run.rng_state is None:
            run.take_own_rng()
    collectors = []
    for run in runs:
        with run.own_rng():
            collectors.append(start_collector(run))
    update = update_for(runs) if runs[0].learner is not None else None
    start = time.perf_counter()
    for run in runs:
        run.segment_start = start
    iterators = [iter(collector) for collector in collectors]
    try:
        for _ in range(segment_frames(runs[0]) // train.frames_per_batch):
            ready = []
            count = 0
            for run, iterator in zip(runs, iterators, strict=True):
                with run.own_rng():
                    batch = next(iterator)
                ready.append(after_batch(run, batch))
                count = train.utd_ratio * batch.numel()
            metrics: list[dict[str, float]] = [{} for _ in runs]
            if all(ready):
                metrics = update.step(count)
            elif any(ready):
                _refuse_split(runs, ready)
            for run, run_metrics in zip(runs, metrics, strict=True):
                with run.own_rng():
                    end_of_batch(run, loggers.get(id(run)), run_metrics)
            if progress is not None:
                show_progress(progress, runs[0], train.frames_per_batch)
    finally:
        if update is not None:
            update.close()
        elapsed = time.perf_counter() - start
        for run, collector in zip(runs, collectors, strict=True):
            collector.shutdown(close_env=False)
            run.wall_clock += elapsed
    for run in runs:
        run.writer.flush()  # a no-op after the cut batch; kept for a segment that broke off


def _refuse_split(runs: list[Run], ready: list[bool]) -> None:
    waiting = [f"seed {run.seed} ({len(run.buffer)} stored)"
               for run, ok in zip(runs, ready, strict=True) if not ok]
    going = [run.seed for run, ok in zip(runs, ready, strict=True) if ok]
    raise ConfigError(
        f"seeds: at {runs[0].frames} frames seeds {going} can start updating but "
        f"{', '.join(waiting)} hold fewer than batch_size={runs[0].train.batch_size} "
        "transitions; "
        "stacked seeds update in lockstep. Raise update_after, or run these seeds "
        "separately (their checkpoints resume either way)")
