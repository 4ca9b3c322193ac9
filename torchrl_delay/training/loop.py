"""The train loop: open a run (or resume it, or skip it), run its segments, checkpoint it,
finish it.

A run's update is the one its agent declares
([`update_for`][torchrl_delay.training.updates.update_for]): its seed stack, or its learner's own
losses. The segments are [`segments`][torchrl_delay.training.segments]'s, the run's objects
[`run`][torchrl_delay.training.run]'s. The config is validated once, where it enters (`train`
takes a plain dict too); everything below reads the
[`TrainConfig`][torchrl_delay.training.config.TrainConfig].

Training runs in *segments* of ``checkpoint_every`` frames. Each segment starts from
seeds derived from (seed, segment index), with fresh episodes; it ends by releasing the
pending transitions (the episodes were cut there) and writing an atomic checkpoint. A run
killed at any point restarts from its last checkpoint and, because the next segment
starts from the same seeds either way, takes exactly the path an uninterrupted run takes.
The cost is one extra episode cut every ``checkpoint_every`` frames, stored as a
truncation (``("next", "truncated")`` and done true, never terminated: learners bootstrap
through it, and slice samplers do not join it to the next segment's first episode).

Why a plain loop and not ``torchrl.trainers.Trainer``: the Trainer keeps one collector for
the whole run, so it cannot restart segments from derived seeds, and its checkpoint would
miss the causal writer's pending transitions. Over the same objects it also measured 7 %
slower (``benchmarks/train_throughput.py``). The pieces are TorchRL's all the same:
``Collector``, ``TensorDictReplayBuffer``, ``SoftUpdate`` and its loggers.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from torchrl_delay.checks import Interrupted
from torchrl_delay.training.checkpoint import atomic_save, atomic_write_json, atomic_write_text
from torchrl_delay.training.config import ConfigError, TrainConfig, validate
from torchrl_delay.training.records import (
    check_same_run,
    code_record,
    read_json,
    read_torch,
)
from torchrl_delay.training.run import Run, derived_seed, evaluate
from torchrl_delay.training.run_folder import check_run_folder, drop_csv_rows_after
from torchrl_delay.training.run_lock import hold_run_lock
from torchrl_delay.training.segments import (
    after_batch,
    end_of_batch,
    run_segment,
    segment_frames,
    start_collector,
)
from torchrl_delay.transforms._common import transforms_of

__all__ = ["PROGRESS_NAME", "Opening", "Run", "after_batch", "close_logger", "derived_seed",
           "end_of_batch", "evaluate", "finish_run", "inspect_run", "interruptible",
           "make_logger", "open_run", "progress_bar", "run_segment", "save_checkpoint",
           "segment_frames", "start_collector", "start_run", "train"]

#: written beside each checkpoint: {"frames": ..., "total_frames": ...}
PROGRESS_NAME = "progress.json"


def make_logger(train: TrainConfig, run_dir: Path):
    """The TorchRL logger ``train.logger`` names, writing under ``run_dir / "logs"``."""
    kind = train.logger
    if kind == "none":
        return None
    from torchrl.record.loggers import get_logger

    return get_logger(kind, logger_name=str(run_dir), experiment_name="logs",
                      **({"project": train.wandb_project} if kind == "wandb" else {}))


def close_logger(logger) -> None:
    """Ends a TorchRL logger (``Logger.close``: flush, then its experiment's finish or
    close) and closes the files a CSV logger keeps open."""
    if logger is None:
        return
    logger.close()
    for handle in getattr(logger.experiment, "files", {}).values():
        handle.close()


def train(cfg: TrainConfig | Mapping, extra_files: Mapping[str, str] | None = None
          ) -> dict[str, Any]:
    """Trains (or resumes, or skips a finished run); returns the run's summary. ``cfg``: the
    run's [`TrainConfig`][torchrl_delay.training.config.TrainConfig], or the plain values of one
    (validated here, once).

    Holds the run folder's lock throughout (`torchrl_delay.training.run_lock`): a
    second process given the same ``run_dir`` is refused instead of interleaving with it.
    A folder that is not the run's (`check_run_folder`) is refused before the lock is taken. After
    each checkpoint, ``progress.json`` says how many frames the run has, so a queue can tell how
    much of a resumable run is left without loading its checkpoint. Ctrl-C ends it with
    `Interrupted`, naming the frames the checkpoint holds.
    """
    config = validate(cfg)  # a rejected config writes nothing, not even the lock
    run_dir = Path(config.run_dir)
    check_run_folder(run_dir)
    with hold_run_lock(run_dir):
        return _train_holding_lock(config, run_dir, extra_files)


def _train_holding_lock(config: TrainConfig, run_dir: Path,
                        extra_files: Mapping[str, str] | None) -> dict[str, Any]:
    opened = open_run(config, extra_files)
    if not isinstance(opened, Run):
        return opened
    run = opened
    logger = progress = None
    try:  # the envs and the logger are closed however the run ends
        logger = make_logger(run.train, run_dir)
        progress = progress_bar(run.train, run.frames)
        run.take_own_rng()  # as one seed of seeds=[...] does: the same draws
        with interruptible([run]):
            while run.frames < run.train.total_frames:
                run_segment([run], {id(run): logger}, progress)
                save_checkpoint(run)
        return finish_run(run)
    finally:
        if progress is not None:
            progress.close()
        close_logger(logger)
        run.close()


@contextmanager
def interruptible(runs: Sequence[Run]) -> Iterator[None]:
    """Ctrl-C in the block becomes `Interrupted`, which says
    where each run's checkpoint stands and how to go on."""
    try:
        yield
    except KeyboardInterrupt:
        if not runs:
            raise Interrupted("interrupted before any training") from None
        saved = sorted({run.checkpoint_frames for run in runs})
        where = (f"{saved[0]} frames" if len(saved) == 1
                 else "frames " + ", ".join(map(str, saved)) + " (by seed)")
        raise Interrupted(f"interrupted; the checkpoint holds {where} of "
                          f"{runs[0].train.total_frames}: run the same command to resume"
                          ) from None


@dataclass
class Opening:
    """What a run folder holds for a request, read and checked but nothing written: a new
    run (``state`` None) or a checkpoint to resume (``state``), with the note to print."""

    train: TrainConfig
    run_dir: Path
    state: dict[str, Any] | None = None
    note: str | None = None


def inspect_run(train: TrainConfig) -> Opening | dict[str, Any]:
    """The [`Opening`][torchrl_delay.training.loop.Opening] of ``cfg``'s run folder, or the summary
    of a finished run (there is nothing to do). Reads only: a request that would train something
    else than the run the folder holds is refused here
    ([`check_same_run`][torchrl_delay.training.records.check_same_run], naming each differing key),
    so that a caller can check every run before writing any."""
    cfg = train.record()
    run_dir = Path(train.run_dir)
    check_run_folder(run_dir)
    summary_path, checkpoint_path = run_dir / "summary.json", run_dir / "checkpoint.pt"
    if summary_path.exists():
        summary = read_json(summary_path)
        if summary.get("finished"):
            recorded = read_json(run_dir / "config.json")
            check_same_run(recorded, cfg, run_dir=run_dir, frames=summary["frames"],
                           finished=True)
            print(f"{run_dir}: finished already ({summary['frames']} frames); nothing to do")
            return summary
    if not checkpoint_path.exists():
        return Opening(train, run_dir)
    if not train.resume:
        raise ConfigError(
            f"resume: false, but {checkpoint_path} exists; pass resume=true to go on from it "
            "or choose another run_dir"
        )
    state = read_torch(checkpoint_path, "checkpoint", "delete it to train the run from "
                       "the start, or restore it from a copy")
    recorded = state.get("config") or read_json(run_dir / "config.json")
    note = check_same_run(recorded, cfg, run_dir=run_dir, frames=state["frames"],
                          finished=False)
    return Opening(train, run_dir, state, note)


def start_run(opening: Opening, extra_files: Mapping[str, str] | None = None) -> Run:
    """Builds the run of an [`Opening`][torchrl_delay.training.loop.Opening] (resumed from its
    checkpoint if it has one) and writes its record: ``config.json``, ``run_files.json`` and
    ``extra_files`` (name -> text, e.g. the recipe's Hydra config). The caller holds the run
    folder's lock."""
    train, run_dir, state = opening.train, opening.run_dir, opening.state
    cfg = train.record()
    if opening.note:
        print(opening.note)
    torch.set_num_threads(train.threads)
    run = Run(train)
    if state is not None:
        run.load_state_dict(state)
    code = code_record(cfg)
    changes = run.record_code(code)
    run.files.claim(["config.json", *(extra_files or {}),
                     *(["evaluations.json"] if state is not None else [])])
    atomic_write_json({**cfg, "git_commit": code["git_commit"], "environment":
                       code["environment"], "code_history": run.code_history},
                      run_dir / "config.json")
    for name, text in (extra_files or {}).items():
        (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(text, run_dir / name)
    if state is not None:
        drop_csv_rows_after(run.files, run.frames)
        atomic_write_json(run.evaluations, run_dir / "evaluations.json")
        print(f"{run_dir}: resumed at {run.frames} frames")
        if changes:
            print(f"{run_dir}: resumed on other code than its last stretch of training "
                  f"({'; '.join(changes)}); config.json and summary.json list each stretch "
                  "in code_history")
    return run


def open_run(train: TrainConfig, extra_files: Mapping[str, str] | None = None
             ) -> Run | dict[str, Any]:
    """The run of ``cfg``, resumed from its checkpoint if it has one; or the summary of a
    finished run (there is nothing to do): [`inspect_run`][torchrl_delay.training.loop.inspect_run],
    then [`start_run`][torchrl_delay.training.loop.start_run]. The caller holds the run folder's
    lock."""
    opened = inspect_run(train)
    return start_run(opened, extra_files) if isinstance(opened, Opening) else opened


def save_checkpoint(run: Run) -> None:
    """The run's checkpoint, then ``progress.json`` (its frames, for a queue to read)."""
    run.files.claim(["checkpoint.pt", PROGRESS_NAME])
    atomic_save(run.state_dict(), run.run_dir / "checkpoint.pt")
    run.checkpoint_frames = run.frames
    atomic_write_json({"frames": run.frames, "total_frames": run.train.total_frames},
                      run.run_dir / PROGRESS_NAME)


def finish_run(run: Run, **extra: Any) -> dict[str, Any]:
    """Writes ``policy.pt`` and ``summary.json`` (with ``extra``); returns the summary. A
    learning run that made no update says so."""
    summary = {**_summary(run), **extra}
    if run.learner is not None:
        if run.updates == 0:
            print(f"{run.run_dir}: warning: finished with 0 updates ({len(run.buffer)} "
                  f"transitions stored, batch_size {run.train.batch_size}, update_after "
                  f"{run.train.update_after}): the policy is its initialisation",
                  file=sys.stderr)
        run.files.claim(["policy.pt"])
        atomic_save({"policy": run.policy.state_dict(), "config": run.train.record()},
                    run.run_dir / "policy.pt")
    run.files.claim(["summary.json"])
    atomic_write_json(summary, run.run_dir / "summary.json")
    return summary


#: seconds between progress lines when stderr is not a terminal (a log file): tqdm's advice
#: for non-TTY output is a long ``mininterval``; a 1M-step run then writes a few hundred lines
PROGRESS_LOG_INTERVAL_S = 60.0


def progress_bar(train: TrainConfig, initial: int, label: str | None = None):
    """tqdm over the run's frames (labelled with the agent's name, or ``label``), or None
    with ``progress: false``."""
    if not train.progress:
        return None
    from tqdm import tqdm

    terminal = sys.stderr.isatty()
    return tqdm(total=train.total_frames, initial=initial, desc=label or train.algo.name,
                mininterval=0.1 if terminal else PROGRESS_LOG_INTERVAL_S,
                maxinterval=10.0 if terminal else 10 * PROGRESS_LOG_INTERVAL_S)


def _summary(run: Run) -> dict[str, Any]:
    train = run.train
    last = run.evaluations[-1] if run.evaluations else None
    # the code this process imported: its last stretch's record, taken when the run opened
    code = run.code_history[-1] if run.code_history else code_record(run.train.record())
    delay_counts = {
        name: int(getattr(t, name)) for t in transforms_of(run.env)
        for name in ("late_states", "skipped_states", "frozen_steps") if hasattr(t, name)
    }
    simulated = [bool(t.draws_delays) for t in transforms_of(run.env)
                 if hasattr(t, "draws_delays")]
    if simulated:  # False: the conservative agent skipped drawing delays (Proposition 3.1)
        delay_counts["arrivals_simulated"] = all(simulated)
    return {
        "finished": True,
        "algo": train.algo.name, "env": train.env.id, "delay": train.record()["delay"],
        "max_delay": train.max_delay,
        "seed": run.seed,
        "frames": run.frames, "updates": run.updates, "episodes": run.episodes,
        "final_eval_return": None if last is None else last["mean"],
        "final_eval_std": None if last is None else last["std"],
        "evaluations": run.evaluations, "replay": run.writer.counts(), **delay_counts,
        "wall_clock_s": run.wall_clock, "git_commit": code["git_commit"],
        "environment": code["environment"], "code_history": run.code_history,
    }
