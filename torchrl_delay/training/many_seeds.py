"""K seeds of one experiment in one process: ``python recipes/train.py seeds=[0,1,2,3,4]``.

Each seed is the run its single-seed command makes (``seed=k``): its own envs, delay
streams, network initialisation, replay buffer, causal writer, torch RNG stream, run
folder (the same files, lock and resume) and logger. What the seeds share is the update:
their losses' parameters are stacked on a leading seed dimension (the agent's
``AlgoConfig.seed_stack``: [`SeedStack`][torchrl_delay.objectives.seed_stack.SeedStack] for the
SAC family, [`DCACSeedStack`][torchrl_delay.objectives.dcac_stack.DCACSeedStack] for DC/AC), so
every layer of every seed and twin is one batched matrix product and the per-op overhead is paid
once.

Lockstep: the seeds collect a batch each, in turn, then take one stacked update per
collected frame. Each seed's draws (the collector's actions, its replay indices, the
loss's noise) come from its own RNG stream, swapped in around each of its steps
([`Run.own_rng`][torchrl_delay.training.run.Run.own_rng]), in the order its single-seed run draws
them; so seed k of a K-seed run collects the same transitions, samples the same indices and draws
the same noise as the single-seed run, and only the summation order inside the batched matrix
products differs (``tests/test_many_seeds.py``).

Resume: each seed checkpoints into its own folder, in the single-seed format (a seed can
be resumed alone, or with others). A K-seed run killed and resumed equals the
uninterrupted K-seed run bitwise. Seeds found at different frame counts (a kill between
two seeds' checkpoints, or a seed started alone) are brought level segment by segment,
the furthest behind first; a stack of another size sums in another order, so those seeds
then equal the uninterrupted run to floating-point rounding, not bitwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from torchrl_delay.training.config import ConfigError, TrainConfig, validate
from torchrl_delay.training.loop import (
    Opening,
    Run,
    close_logger,
    finish_run,
    inspect_run,
    interruptible,
    make_logger,
    progress_bar,
    save_checkpoint,
    start_run,
)
from torchrl_delay.training.run_folder import check_run_folder
from torchrl_delay.training.run_lock import hold_run_lock
from torchrl_delay.training.segments import run_segment
from torchrl_delay.training.updates import stack_refusal

__all__ = ["SEED_KEYS", "configs_for_seeds", "train_seeds"]

#: the keys in which the configs of one K-seed run may differ
SEED_KEYS = ("seed", "run_dir")


def configs_for_seeds(cfg: Mapping, seeds: Sequence[int], run_dir_of) -> list[dict]:
    """One config per seed: ``cfg`` with ``seed`` and ``run_dir`` (``run_dir_of(seed)``)."""
    return [{**cfg, "seed": seed, "seeds": None, "run_dir": str(run_dir_of(seed))}
            for seed in seeds]


def train_seeds(cfgs: Sequence[TrainConfig | Mapping],
                extra_files: Sequence[Mapping[str, str] | None] | None = None
                ) -> list[dict[str, Any]]:
    """Trains the runs of ``cfgs`` (one experiment, one config per seed: a
    [`TrainConfig`][torchrl_delay.training.config.TrainConfig] each, or its plain values,
    validated here once) in one process; returns their summaries, in order. Refuses configs
    that differ beyond the seed, and agents whose losses cannot be stacked, before anything is
    built. ``extra_files``: per config, the files
    [`open_run`][torchrl_delay.training.loop.open_run] adds to its folder."""
    trains = _check(cfgs)
    for train in trains:
        check_run_folder(Path(train.run_dir))
    with ExitStack() as locks:
        for train in trains:
            locks.enter_context(hold_run_lock(Path(train.run_dir)))
        return _train_holding_locks(trains, extra_files or [None] * len(cfgs))


def _check(cfgs: Sequence[TrainConfig | Mapping]) -> list[TrainConfig]:
    """The configs validated, once they are found to be the seeds of one experiment."""
    if not cfgs:
        raise ConfigError("seeds: at least one seed expected, got none")
    trains = [validate(cfg) for cfg in cfgs]
    records = [train.record() for train in trains]
    first, algo = records[0], trains[0].algo
    for cfg in records[1:]:
        differing = sorted(key for key in set(first) | set(cfg)
                           if key not in SEED_KEYS and first.get(key) != cfg.get(key))
        if differing:
            raise ConfigError(f"seeds: the configs differ in {differing}; one process trains "
                              "the seeds of one experiment (they may differ in seed only)")
    seeds = [train.seed for train in trains]
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: got {seeds}; each seed at most once")
    run_dirs = [str(Path(train.run_dir).resolve()) for train in trains]
    if len(set(run_dirs)) != len(run_dirs):
        raise ConfigError("run_dir: two seeds share a run folder; run_dir must depend on "
                          "${seed} (train.yaml's does)")
    if algo.seed_stack is None:
        raise ConfigError(
            f"seeds: algo {algo.name!r} (learner {algo.learner!r}) runs one seed per "
            f"process: {algo.unstacked}; run its seeds separately "
            "(recipes/train.py -m seed=0,1,2)")
    return trains


def _train_holding_locks(cfgs: Sequence[TrainConfig],
                         extra_files: Sequence[Mapping[str, str] | None]) -> list[dict[str, Any]]:
    runs: list[Run] = []
    loggers: dict[int, Any] = {}
    progress = None
    try:  # every opened run's envs and logger are closed however the process ends
        # every seed's folder is read and checked before any is written: a refusal of one
        # seed leaves them all as they were
        inspected = [inspect_run(cfg) for cfg in cfgs]
        opened = []
        for item, files in zip(inspected, extra_files, strict=True):
            opened.append(start_run(item, files) if isinstance(item, Opening) else item)
            if isinstance(opened[-1], Run):
                runs.append(opened[-1])
        for run in runs:
            run.take_own_rng()
            why = stack_refusal(run)
            if why is not None:
                raise ConfigError(f"seeds: algo {run.algo.name!r}'s loss cannot be "
                                  f"stacked ({why}); run its seeds separately")
        loggers.update({id(run): make_logger(run.train, run.run_dir) for run in runs})
        if runs:
            train = runs[0].train
            progress = progress_bar(train, min(run.frames for run in runs),
                                    label=f"{train.algo.name} x{len(runs)}")
        with interruptible(runs):
            while True:
                behind = [run for run in runs if run.frames < run.train.total_frames]
                if not behind:
                    break
                lowest = min(run.frames for run in behind)
                group = [run for run in behind if run.frames == lowest]
                run_segment(group, loggers)
                for run in group:
                    save_checkpoint(run)
                if progress is not None:
                    progress.update(min(run.frames for run in runs) - progress.n)
        seeds = [c.seed for c in cfgs]
        finished = {id(run): finish_run(run, process_seeds=seeds) for run in runs}
        return [finished.get(id(item), item) for item in opened]
    finally:
        if progress is not None:
            progress.close()
        for run in runs:
            close_logger(loggers.get(id(run)))
            run.close()
