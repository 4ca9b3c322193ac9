"""One training run's objects and counters ([`Run`][torchrl_delay.training.run.Run]), and what
derives its seeds.

A [`Run`][torchrl_delay.training.run.Run] holds the envs, the learner, its optimiser, the causal
replay and the counters of one seed of one experiment; `Run.state_dict` is its checkpoint. The
segments that advance it are [`segments`][torchrl_delay.training.segments]'s; the loop that
opens, checkpoints and finishes it is [`loop`][torchrl_delay.training.loop]'s.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase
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
from torchrl_delay.training.checkpoint import buffer_state, restore_buffer
from torchrl_delay.training.config import TrainConfig, resolve_device
from torchrl_delay.training.records import code_changes
from torchrl_delay.training.run_folder import RunFiles
from torchrl_delay.transforms import SeededTransform

__all__ = ["Run", "derived_seed", "evaluate", "evaluate_episodes"]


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
    return [ret for ret, _ in evaluate_episodes(env, policy, episodes, seed, max_steps, on_step)]


def evaluate_episodes(
    env: EnvBase, policy, episodes: int, seed: int, max_steps: int,
    on_step: Callable[[int, EnvBase], None] | None = None,
) -> list[tuple[float, int]]:
    """(undiscounted return, steps) of each of ``episodes`` deterministic episodes: an
    episode shorter than ``max_steps`` ended on a terminal step (the agent fell)."""
    episodes_run = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for episode in range(episodes):
            seed_env(env, derived_seed(seed, "episode", episode))
            callback = None if on_step is None else (lambda e, _td, k=episode: on_step(k, e))
            rollout = env.rollout(max_steps, policy, break_when_any_done=True, callback=callback)
            episodes_run.append((float(rollout["next", "reward"].sum()), rollout.shape[-1]))
    return episodes_run


class Run:
    """One training run's objects and counters; `state_dict` is its checkpoint.

    ``train``, the run's validated [`TrainConfig`][torchrl_delay.training.config.TrainConfig], is
    what everything reads; its [`record`][torchrl_delay.training.config.TrainConfig.record] is what
    the run saves.
    """

    def __init__(self, train: TrainConfig) -> None:
        self.train = train
        self.algo = train.algo
        self.run_dir = Path(train.run_dir)
        #: the names of the files this run wrote into its folder
        self.files = RunFiles(self.run_dir)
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
            keys = self.learner.stored_keys(self.env)
        self.buffer = make_replay_buffer(train, self.env)
        self.writer = CausalWriter(self.buffer, train.max_delay, keys=keys)
        self.frames = self.updates = self.episodes = 0
        self.checkpoint_frames = 0  # the frames its last checkpoint holds
        self.evaluations: list[dict[str, Any]] = []
        self.wall_clock = 0.0  # seconds spent in finished segments (collect + learn + eval)
        self.segment_start = time.perf_counter()
        self.segment_end = 0  # the frame count at which the running segment cuts its episodes
        #: this run's torch RNG state while other runs of the process use the global one
        #: (several seeds in one process,
        #: [`torchrl_delay.training.many_seeds`][torchrl_delay.training.many_seeds])
        self.rng_state: tuple[torch.Tensor, torch.Tensor | None] | None = None
        #: one [`code_record`][torchrl_delay.training.records.code_record] per stretch of training,
        #: each with the frame count it began at (``from_frames``)
        self.code_history: list[dict[str, Any]] = []

    def close(self) -> None:
        """Closes the run's environments (its training and its evaluation env)."""
        for env in (self.env, self.eval_env):
            if not env.is_closed:
                env.close()

    def record_code(self, code: Mapping[str, Any]) -> list[str]:
        """Starts a stretch of `code_history` at the current frames where ``code``
        differs from the last stretch's (or there is none yet: a new run, or a checkpoint
        from before the history was kept); returns what differs from the last stretch."""
        changes = code_changes(self.code_history[-1], code) if self.code_history else []
        if changes or not self.code_history:
            self.code_history.append({"from_frames": self.frames, **code})
        return changes

    def take_own_rng(self) -> None:
        """From now on the run keeps its own RNG stream (see
        [`own_rng`][torchrl_delay.training.run.Run.own_rng])."""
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
            "config": self.train.record(),  # what it trains (a resume compares to it)
            "code_history": self.code_history,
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
        self.checkpoint_frames = self.frames
        self.episodes, self.evaluations = state["episodes"], list(state["evaluations"])
        self.wall_clock = state["wall_clock"]
        self.code_history = list(state.get("code_history", []))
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
        """``count`` updates of this run alone, through its agent's one update
        ([`update_for`][torchrl_delay.training.updates.update_for]), as a segment takes them
        after a batch; returns the metrics' means."""
        from torchrl_delay.training.updates import update_for

        update = update_for([self])
        try:
            return update.step(count)[0]
        finally:
            update.close()
