"""The train loop: TorchRL's Collector, a causal replay buffer, SAC/BPQL updates, resume.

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
miss the causal writer's pending transitions. Over the same objects it also measured 2 %
slower (``benchmarks/train_throughput.py``). The pieces are TorchRL's all the same:
``Collector``, ``TensorDictReplayBuffer``, ``SoftUpdate`` and its loggers.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.envs.utils import RandomPolicy

from torchrl_delay.objectives.optim import fused_adam
from torchrl_delay.replay import CausalWriter
from torchrl_delay.training.builders import (
    make_env,
    make_learner,
    make_replay_buffer,
    seed_env,
    transforms_of,
)
from torchrl_delay.training.checkpoint import (
    atomic_save,
    atomic_write_json,
    buffer_state,
    restore_buffer,
)
from torchrl_delay.training.config import ConfigError, TrainConfig, resolve_device, validate
from torchrl_delay.training.records import check_same_run, environment, read_json, read_torch
from torchrl_delay.training.run_lock import hold_run_lock
from torchrl_delay.transforms import SeededTransform

__all__ = ["PROGRESS_NAME", "Run", "derived_seed", "evaluate", "finish_run", "make_logger",
           "open_run", "progress_bar", "run_segment", "save_checkpoint", "train"]

#: written beside each checkpoint: {"frames": ..., "total_frames": ...}
PROGRESS_NAME = "progress.json"


def derived_seed(seed: int, *tags: Any) -> int:
    """A seed that depends only on (seed, tags): the same after a resume."""
    text = "/".join(str(t) for t in (seed, *tags))
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16)


def evaluate(
    env: EnvBase, policy, episodes: int, seed: int, max_steps: int,
    on_step: Callable[[int, EnvBase], None] | None = None,
) -> list[float]:
    """Undiscounted returns of ``episodes`` deterministic episodes under the env's delays.

    ``on_step(episode, env)`` runs after every step (e.g. to render a frame).
    """
    returns = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for episode in range(episodes):
            seed_env(env, derived_seed(seed, "episode", episode))
            callback = None if on_step is None else (lambda e, _td, k=episode: on_step(k, e))
            rollout = env.rollout(max_steps, policy, break_when_any_done=True, callback=callback)
            returns.append(float(rollout["next", "reward"].sum()))
    return returns


def _git_commit() -> str:
    """HEAD of the code's checkout, with ``-dirty`` when its tracked files differ from it."""
    where = Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=where, timeout=10).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                 capture_output=True, text=True, cwd=where, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not head:
        return "unknown"
    return f"{head}-dirty" if changed.stdout.strip() else head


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


#: the update's metrics a run logs, where its learner reports them
LOGGED_METRICS = ("loss_actor", "loss_qvalue", "loss_value", "alpha", "entropy", "loss_model",
                  "model_error", "steps_used", "first_step_off_policy", "loss_reconstruction",
                  "loss_kl", "reconstruction_error")


class Run:
    """One training run's objects and counters; :meth:`state_dict` is its checkpoint.

    ``cfg`` is the run's record (the plain config it saves); ``train``, its validated
    :class:`~torchrl_delay.training.config.TrainConfig`, is what everything reads.
    """

    def __init__(self, cfg: Mapping) -> None:
        self.cfg = cfg
        self.train = train = validate(cfg)
        self.algo = train.algo
        self.run_dir = Path(train.run_dir)
        self.seed = train.seed
        self.device = resolve_device(train.device)
        torch.manual_seed(derived_seed(self.seed, "init"))  # network initialisation
        self.env = make_env(train, self.seed, device=self.device)
        self.eval_env = make_env(train, self.seed + 1, device=self.device)
        self.learner = make_learner(train, self.env)
        if self.learner is None:  # no learner: uniform random actions
            self.policy: TensorDictModuleBase = RandomPolicy(self.env.full_action_spec)
            self.loss = self.optimizer = self.updater = None
            keys = None
        else:
            self.loss = self.learner.loss
            self.policy = self.learner.policy  # shares the actor's parameters
            self.optimizer = fused_adam(self.learner.parameter_groups(), lr=train.lr)
            self.updater = self.learner.updater
            keys = self.learner.in_keys
        self.buffer = make_replay_buffer(train, self.device)
        replay_delay = 0 if self.algo.view == "none" else train.delay.max_delay
        self.writer = CausalWriter(self.buffer, replay_delay, keys=keys)
        self.frames = self.updates = self.episodes = 0
        self.evaluations: list[dict[str, Any]] = []
        self.wall_clock = 0.0  # seconds spent in finished segments (collect + learn + eval)
        self.segment_start = time.perf_counter()
        self.segment_end = 0  # the frame count at which the running segment cuts its episodes
        #: this run's torch RNG state while other runs of the process use the global one
        #: (several seeds in one process, :mod:`torchrl_delay.training.many_seeds`)
        self.rng_state: tuple[torch.Tensor, torch.Tensor | None] | None = None

    def close(self) -> None:
        """Closes the run's environments (its training and its evaluation env)."""
        for env in (self.env, self.eval_env):
            if not env.is_closed:
                env.close()

    def take_own_rng(self) -> None:
        """From now on the run keeps its own RNG stream (see :meth:`own_rng`)."""
        self.rng_state = (torch.get_rng_state(), torch.cuda.get_rng_state(self.device)
                          if self.device.type == "cuda" else None)

    @contextmanager
    def own_rng(self) -> Iterator[None]:
        """Draws inside use this run's RNG stream, as if the run had the process alone."""
        cuda = self.device.type == "cuda"
        if self.rng_state is not None:
            torch.set_rng_state(self.rng_state[0])
            if cuda:
                torch.cuda.set_rng_state(self.rng_state[1], self.device)
        try:
            yield
        finally:
            self.rng_state = (torch.get_rng_state(),
                              torch.cuda.get_rng_state(self.device) if cuda else None)

    def state_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames, "updates": self.updates, "episodes": self.episodes,
            "evaluations": self.evaluations, "wall_clock": self.wall_clock,
            "config": dict(self.cfg),  # what this checkpoint trains (a resume compares to it)
            "loss": None if self.learner is None else self.learner.state_dict(),
            "optimizer": None if self.optimizer is None else self.optimizer.state_dict(),
            "buffer": buffer_state(self.buffer), "writer": self.writer.state_dict(),
            **self._rng_entries(),
            # the delay transforms' queues and counters (late, skipped, frozen, ...)
            "delay_transforms": [t.state_dict() for t in self._delay_transforms()],
        }

    def _rng_entries(self) -> dict[str, torch.Tensor | None]:
        if self.rng_state is not None:
            return {"torch_rng": self.rng_state[0], "cuda_rng": self.rng_state[1]}
        return {"torch_rng": torch.get_rng_state(),
                "cuda_rng": torch.cuda.get_rng_state(self.device)
                if self.device.type == "cuda" else None}

    def _delay_transforms(self) -> list[SeededTransform]:
        return [t for t in transforms_of(self.env) if isinstance(t, SeededTransform)]

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.frames, self.updates = state["frames"], state["updates"]
        self.episodes, self.evaluations = state["episodes"], list(state["evaluations"])
        self.wall_clock = state["wall_clock"]
        if self.learner is not None:
            self.learner.load_state_dict(state["loss"])
            self.optimizer.load_state_dict(state["optimizer"])
        restore_buffer(self.buffer, state["buffer"])
        self.writer.load_state_dict(state["writer"])
        torch.set_rng_state(state["torch_rng"])
        if state.get("cuda_rng") is not None and self.device.type == "cuda":
            torch.cuda.set_rng_state(state["cuda_rng"], self.device)
        if self.rng_state is not None:
            self.rng_state = (state["torch_rng"], state.get("cuda_rng"))
        # a checkpoint from before the transforms' state was kept restarts their counters
        for transform, saved in zip(self._delay_transforms(), state.get("delay_transforms", []),
                                    strict=False):
            transform.load_state_dict(saved)

    def update(self, count: int) -> dict[str, float]:
        totals: dict[str, torch.Tensor] = {}
        sequential = self.train.update_order == "sequential"
        every = self.learner.periodic_every
        for done in range(1, count + 1):
            batch = self.buffer.sample()
            if sequential:
                losses = self._sequential_step(batch)
            else:
                losses = self.learner.losses(batch)
                self._step(losses)
            self.updater.step()
            if every and (self.updates + done) % every == 0:  # VDPO's KL burst
                for _ in range(every):
                    burst = self.learner.periodic_losses(self.buffer.sample())
                    self._step(burst)
                losses = {**losses, **burst}
            for key in LOGGED_METRICS:
                if key in losses:
                    totals[key] = totals.get(key, 0.0) + losses[key].detach()
        self.updates += count
        return {key: float(value) / count for key, value in totals.items()}

    def _step(self, losses: Mapping[str, torch.Tensor]) -> None:
        """One optimiser step on the sum of the ``loss_*`` terms.

        Adam skips the parameters the terms do not reach (their gradients stay None), so a
        step on some terms moves only the parameters they depend on.
        """
        terms = [value for key, value in losses.items() if key.startswith("loss_")]
        if not terms:  # nothing to step this update (e.g. a delayed actor's off turn)
            return
        total = sum(terms)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()

    def _sequential_step(self, batch) -> dict[str, torch.Tensor]:
        """BPQL's code's order (``update_order: sequential``): the critic (and the model)
        take their step first; then the actor and temperature terms, computed on the critic
        just updated, take theirs. The same terms and noise draws as one joint step."""
        critic = self.learner.critic_losses(batch)
        self._step(critic)
        actor = self.learner.actor_losses(batch)
        self._step(actor)
        return {**critic, **actor}


def train(cfg: Mapping, extra_files: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Trains (or resumes, or skips a finished run); returns the run's summary.

    Holds the run folder's lock throughout (:mod:`torchrl_delay.training.run_lock`): a
    second process given the same ``run_dir`` is refused instead of interleaving with it.
    After each checkpoint, ``progress.json`` says how many frames the run has, so a queue
    can tell how much of a resumable run is left without loading its checkpoint.
    """
    run_dir = Path(validate(cfg).run_dir)  # a rejected config writes nothing, not even the lock
    with hold_run_lock(run_dir):
        return _train_holding_lock(cfg, run_dir, extra_files)


def _train_holding_lock(cfg: Mapping, run_dir: Path,
                        extra_files: Mapping[str, str] | None) -> dict[str, Any]:
    opened = open_run(cfg, extra_files)
    if not isinstance(opened, Run):
        return opened
    run = opened
    logger = progress = None
    try:  # the envs and the logger are closed however the run ends
        logger = make_logger(run.train, run_dir)
        progress = progress_bar(run.train, run.frames)
        while run.frames < run.train.total_frames:
            run_segment(run, logger, progress)
            save_checkpoint(run)
        return finish_run(run)
    finally:
        if progress is not None:
            progress.close()
        close_logger(logger)
        run.close()


def open_run(cfg: Mapping, extra_files: Mapping[str, str] | None = None
             ) -> Run | dict[str, Any]:
    """The run of ``cfg``, resumed from its checkpoint if it has one; or the summary of a
    finished run (there is nothing to do). The caller holds the run folder's lock.

    A run folder that holds a run already is compared with ``cfg`` first
    (:func:`~torchrl_delay.training.records.check_same_run`): a request that would train
    something else is refused, naming each differing key, before anything is written.
    ``extra_files`` (name -> text, e.g. the recipe's Hydra config) are written into the
    folder only once the run is this process's to train."""
    train = validate(cfg)  # before anything is set or written
    run_dir = Path(train.run_dir)
    summary_path, checkpoint_path = run_dir / "summary.json", run_dir / "checkpoint.pt"
    if summary_path.exists():
        summary = read_json(summary_path)
        if summary.get("finished"):
            recorded = read_json(run_dir / "config.json")
            check_same_run(recorded, cfg, run_dir=run_dir, frames=summary["frames"],
                           finished=True)
            print(f"{run_dir}: finished already ({summary['frames']} frames); nothing to do")
            return summary
    if checkpoint_path.exists() and not train.resume:
        raise ConfigError(
            f"resume: false, but {checkpoint_path} exists; pass resume=true to go on from it "
            "or choose another run_dir"
        )
    state = None
    if checkpoint_path.exists():
        state = read_torch(checkpoint_path, "checkpoint", "delete it to train the run from "
                           "the start, or restore it from a copy")
        recorded = state.get("config") or read_json(run_dir / "config.json")
        note = check_same_run(recorded, cfg, run_dir=run_dir, frames=state["frames"],
                              finished=False)
        if note:
            print(note)
    torch.set_num_threads(train.threads)
    run = Run(cfg)
    atomic_write_json({**cfg, "git_commit": _git_commit(), "environment": environment()},
                      run_dir / "config.json")
    for name, text in (extra_files or {}).items():
        (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
        (run_dir / name).write_text(text)
    if state is not None:
        run.load_state_dict(state)
        _drop_csv_rows_after(run_dir / "logs", run.frames)
        atomic_write_json(run.evaluations, run_dir / "evaluations.json")
        print(f"{run_dir}: resumed at {run.frames} frames")
    return run


def save_checkpoint(run: Run) -> None:
    """The run's checkpoint, then ``progress.json`` (its frames, for a queue to read)."""
    atomic_save(run.state_dict(), run.run_dir / "checkpoint.pt")
    atomic_write_json({"frames": run.frames, "total_frames": run.train.total_frames},
                      run.run_dir / PROGRESS_NAME)


def finish_run(run: Run, **extra: Any) -> dict[str, Any]:
    """Writes ``policy.pt`` and ``summary.json`` (with ``extra``); returns the summary."""
    summary = {**_summary(run), **extra}
    if run.learner is not None:
        atomic_save({"policy": run.policy.state_dict(), "config": dict(run.cfg)},
                    run.run_dir / "policy.pt")
    atomic_write_json(summary, run.run_dir / "summary.json")
    return summary


def _drop_csv_rows_after(log_dir: Path, frames: int) -> None:
    """Forgets what the CSV logger wrote after the checkpoint (the resumed run rewrites it).

    TorchRL's CSVLogger appends ``step,value`` rows; without this, the steps between the
    checkpoint and the kill would appear twice.
    """
    for path in log_dir.rglob("*.csv"):
        kept = [line for line in path.read_text().splitlines()
                if line and int(float(line.split(",", 1)[0])) <= frames]
        path.write_text("".join(f"{line}\n" for line in kept))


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
                progress.update(batch.numel())
                if run.evaluations:
                    progress.set_postfix(eval_return=f"{run.evaluations[-1]['mean']:.1f}",
                                         refresh=False)  # printed at the next update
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
        for name, value in metrics.items():
            logger.log_scalar(name, value, step=run.frames)


def _evaluate(run: Run) -> dict[str, float]:
    returns = evaluate(run.eval_env, run.policy, run.train.eval_episodes,
                       derived_seed(run.seed, "eval", run.frames), run.train.env.max_episode_steps)
    mean = sum(returns) / len(returns)
    std = (sum((r - mean) ** 2 for r in returns) / len(returns)) ** 0.5
    wall_clock = run.wall_clock + time.perf_counter() - run.segment_start
    run.evaluations.append({"frames": run.frames, "mean": mean, "std": std, "returns": returns,
                            "updates": run.updates, "wall_clock": wall_clock})
    atomic_write_json(run.evaluations, run.run_dir / "evaluations.json")
    return {"eval/return": mean, "eval/return_std": std}


def _summary(run: Run) -> dict[str, Any]:
    train = run.train
    last = run.evaluations[-1] if run.evaluations else None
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
        "algo": train.algo.name, "env": train.env.id, "delay": dict(run.cfg["delay"]),
        "max_delay": 0 if run.algo.view == "none" else train.delay.max_delay,
        "seed": run.seed,
        "frames": run.frames, "updates": run.updates, "episodes": run.episodes,
        "final_eval_return": None if last is None else last["mean"],
        "final_eval_std": None if last is None else last["std"],
        "evaluations": run.evaluations, "replay": run.writer.counts(), **delay_counts,
        "wall_clock_s": run.wall_clock, "git_commit": _git_commit(),
        "environment": environment(),
    }
