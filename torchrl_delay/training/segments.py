"""Segments: what advances runs from one checkpoint to the next.

Each segment starts its collector from seeds derived from (seed, segment index), stores
every collected batch causally, updates, evaluates when due and logs. The runs of an agent
with a seed stack (``AlgoConfig.seed_stack``: the SAC family's
[`SeedStack`][torchrl_delay.objectives.seed_stack.SeedStack], DC/AC's
[`DCACSeedStack`][torchrl_delay.objectives.dcac_stack.DCACSeedStack]) take their updates from it,
one run or several in lockstep
([`run_stacked_segment`][torchrl_delay.training.segments.run_stacked_segment]): one batched forward,
backward, Adam step and soft update for all. Every other learner updates through its own losses
([`run_segment`][torchrl_delay.training.segments.run_segment], `update`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.envs import ExplorationType
from torchrl.record.loggers import CSVLogger

from torchrl_delay._torchrl import draws_like_random_sampler, random_indices, storage_leaves
from torchrl_delay.objectives.seed_stack import ParameterStack
from torchrl_delay.training.builders import seed_env
from torchrl_delay.training.checkpoint import atomic_write_json
from torchrl_delay.training.config import ConfigError
from torchrl_delay.training.run import LOGGED_METRICS, Run, derived_seed, evaluate_episodes
from torchrl_delay.training.run_folder import csv_log_name

__all__ = ["after_batch", "end_of_batch", "run_segment", "run_stacked_segment",
           "segment_frames", "stack_refusal", "stacked_updates", "start_collector"]


def stack_refusal(run: Run) -> str | None:
    """Why the run's updates cannot come from the seed stack (None: they can)."""
    if run.learner is None:
        return "it has no learner"
    if run.algo.seed_stack is None:
        return run.algo.unstacked
    return run.algo.seed_stack.refusal(run.loss)


def show_progress(progress, run: Run, frames: int) -> None:
    """Advances a progress bar by ``frames``, with the run's last evaluation beside it."""
    progress.update(frames)
    if run.evaluations:
        progress.set_postfix(eval_return=f"{run.evaluations[-1]['mean']:.1f}",
                             refresh=False)  # printed at the next update


def run_segment(run: Run, logger, progress) -> None:
    """Collects and learns until the next checkpoint; episodes restart from derived seeds."""
    collector = start_collector(run)
    start = run.segment_start = time.perf_counter()
    try:
        for batch in collector:
            metrics = run.update(run.train.utd_ratio * batch.numel()) \
                if after_batch(run, batch) else {}
            end_of_batch(run, logger, metrics)
            if progress is not None:
                show_progress(progress, run, batch.numel())
    finally:
        collector.shutdown(close_env=False)
        run.wall_clock += time.perf_counter() - start
    run.writer.flush()  # a no-op after the cut batch; kept for a segment that broke off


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


def run_stacked_segment(runs: list[Run], loggers: Mapping[int, Any], progress=None) -> None:
    """One segment of every run in ``runs`` (all at the same frame count), in lockstep, with
    one stacked update for all (``progress``: a bar advanced batch by batch, for one run)."""
    train = runs[0].train
    collectors = []
    for run in runs:
        with run.own_rng():
            collectors.append(start_collector(run))
    stack = runs[0].algo.seed_stack([run.loss for run in runs], lr=train.lr, tau=train.tau,
                                    sequential=train.update_order == "sequential")
    stack.load([run.loss for run in runs], [run.optimizer for run in runs])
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
                metrics = stacked_updates(stack, runs, count)
            elif any(ready):
                _refuse_split(runs, ready)
            for run, run_metrics in zip(runs, metrics, strict=True):
                with run.own_rng():
                    end_of_batch(run, loggers[id(run)], run_metrics)
            if progress is not None:
                show_progress(progress, runs[0], train.frames_per_batch)
    finally:
        stack.store([run.loss for run in runs], [run.optimizer for run in runs])
        elapsed = time.perf_counter() - start
        for run, collector in zip(runs, collectors, strict=True):
            collector.shutdown(close_env=False)
            run.wall_clock += elapsed
    for run in runs:
        run.writer.flush()


def stacked_updates(stack: ParameterStack, runs: list[Run], count: int
                    ) -> list[dict[str, float]]:
    """``count`` stacked updates; each seed samples its batch and draws its noise from its
    own stream, in its single-seed order (the batch, then
    [`draw_noise`][torchrl_delay.objectives.seed_stack.ParameterStack.draw_noise]'s draws).

    From a flat uniform replay (the SAC family's) the indices are ``buffer.sample()``'s own
    draw (`random_indices`), and the batch is gathered from the
    storage's tensors key by key: 0.08 ms a seed against 0.25 ms for ``sample()`` at 256
    transitions (measured here), the difference being TorchRL's per-call wrappers. Any other
    sampler (DC/AC's slices) is called as it is."""
    device = runs[0].device
    action_size = runs[0].env.full_action_spec[runs[0].env.action_key].shape[-1]
    keys = stack.in_keys
    direct = all(draws_like_random_sampler(run.buffer) for run in runs)
    leaves = [storage_leaves(run.buffer, keys) for run in runs] if direct else None
    totals = {name: torch.zeros(len(runs), device=device) for name in stack.metrics}
    for _ in range(count):
        columns: list[list[torch.Tensor]] = [[] for _ in keys]
        noises = []
        for k, run in enumerate(runs):
            with run.own_rng():
                if direct:
                    index = random_indices(run.buffer, run.train.batch_size)
                else:
                    sample = run.buffer.sample()
                noises.append(stack.draw_noise(run.train.batch_size, action_size, device))
            rows = ([leaf[index] for leaf in leaves[k]] if direct
                    else [sample.get(key) for key in keys])
            for column, row in zip(columns, rows, strict=True):
                column.append(row)
        batch = {key: torch.stack(column) for key, column in zip(keys, columns, strict=True)}
        terms = stack.update(batch, torch.stack(noises, 1))
        for name in stack.metrics:
            totals[name] += terms[name]
    stack.sync_actors([run.loss for run in runs])
    for run in runs:
        run.updates += count
    logged = [name for name in LOGGED_METRICS if name in stack.metrics]  # a single seed's
    means = {name: (totals[name] / count).tolist() for name in logged}
    return [{name: means[name][k] for name in logged} for k in range(len(runs))]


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
