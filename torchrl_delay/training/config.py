"""The train recipe's configuration schema: one dataclass per config group, checked where
it is defined.

[`TrainConfig`][torchrl_delay.training.config.TrainConfig] holds the recipe's keys with their
defaults; one [`AlgoConfig`][torchrl_delay.learners.AlgoConfig] per agent (`LEARNERS`),
[`EnvConfig`][torchrl_delay.training.config.EnvConfig] and one
[`DelayConfig`][torchrl_delay.training.config.DelayConfig] per delay kind are the schemas of the
files in ``configs/algo``, ``configs/env`` and ``configs/delay``, which are thin instances of them
(each names its schema in its defaults list). Importing this module registers the schemas in Hydra's
``ConfigStore``, so that composing ``configs/train.yaml`` types every value (Hydra refuses
``lr=abc`` or an unknown key naming it); ``__post_init__`` makes the checks that types cannot
(ranges, choices, keys that must agree), and [`validate`][torchrl_delay.training.config.validate]
runs all of it on a plain dict, such as a config saved with a run. Every refusal is a
[`ConfigError`][torchrl_delay.checks.ConfigError] whose message names the key and what is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_delay.checks import ConfigError, check_choice, check_int, fail
from torchrl_delay.delays import (
    ConstantDelay,
    DelayProcess,
    LogNormalDelay,
    TruncatedPoissonDelay,
    UniformDelay,
)
from torchrl_delay.learners import LEARNERS, AlgoConfig, BuildContext, learner_schema
from torchrl_delay.objectives.initialisation import INIT_SCHEMES
from torchrl_delay.objectives.sac_family import TEMPERATURE_LOSSES

__all__ = ["ADDED_KEYS", "DELAY_CONFIGS", "LEARNERS", "AlgoConfig", "ConfigError",
           "ConstantDelayConfig", "DelayConfig", "EnvConfig", "LogNormalDelayConfig",
           "NoDelayConfig", "TrainConfig", "TruncatedPoissonDelayConfig", "UniformDelayConfig",
           "delay_config", "delay_process", "load_record", "max_delay_of", "resolve_device",
           "train_config", "validate"]


# --- environment -------------------------------------------------------------------------

ENV_IDS = ("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Humanoid-v5",
           "InvertedPendulum-v5", "Pendulum-v1")


@dataclass
class EnvConfig:
    """A gymnasium task (the schema of ``configs/env/*.yaml``).

    Attributes:
        name: the task's short name (run folders are named after it).
        id: the gymnasium id.
        max_episode_steps: the episode's time limit (a truncation, not a termination).
    """

    name: str = MISSING
    id: str = MISSING
    max_episode_steps: int = MISSING

    def __post_init__(self) -> None:
        check_choice("env.id", self.id, ENV_IDS)
        check_int("env.max_episode_steps", self.max_episode_steps, 1)


# --- delay processes ---------------------------------------------------------------------

@dataclass
class DelayConfig:
    """A delay process (the schema of ``configs/delay/*.yaml``, one subclass per kind).

    A subclass sets ``kind`` and builds its process in `process`; Δmax, the
    conservative agent's Δ and the causal replay delay, is that process's ``max_delay``.

    Attributes:
        name: the process's short name (run folders are named after it).
        kind: which process: none, constant, uniform, truncated_poisson or lognormal.
    """

    #: the fields that are delay bounds, in steps
    step_fields: ClassVar[tuple[str, ...]] = ()
    name: str = MISSING
    kind: str = MISSING

    def process(self) -> DelayProcess | None:
        raise NotImplementedError

    @property
    def max_delay(self) -> int:
        process = self.process()
        return 0 if process is None else int(process.max_delay)

    def __post_init__(self) -> None:
        kind = type(self).kind
        if self.kind != kind:
            fail("delay.kind", self.kind, f"{kind!r} in a {type(self).__name__} (pick another "
                  "delay file: delay=<kind>)")
        for key in self.step_fields:
            value = getattr(self, key)
            if value < 0:
                fail(f"delay.{key}", value, "an integer >= 0 (Δmax < 0 is not a delay)")
        try:
            self.process()  # the process checks the rest of its own arguments
        except (ValueError, TypeError) as error:
            raise ConfigError(f"delay ({self.kind}): {error}") from None


@dataclass
class NoDelayConfig(DelayConfig):
    """No delay (the delay-free agents)."""

    kind: str = "none"

    def process(self) -> None:
        return None


@dataclass
class ConstantDelayConfig(DelayConfig):
    """Every state ``value`` steps late.

    Attributes:
        value: the delay, in steps.
    """

    kind: str = "constant"
    step_fields: ClassVar[tuple[str, ...]] = ("value",)
    value: int = MISSING

    def process(self) -> ConstantDelay:
        return ConstantDelay(self.value)


@dataclass
class UniformDelayConfig(DelayConfig):
    """Uniform on {low, ..., high}; Δmax = high.

    Attributes:
        low, high: the smallest and the largest delay, in steps.
    """

    kind: str = "uniform"
    step_fields: ClassVar[tuple[str, ...]] = ("low", "high")
    low: int = MISSING
    high: int = MISSING

    def __post_init__(self) -> None:
        if 0 <= self.high < self.low:
            fail("delay.low", self.low, f"an integer <= delay.high ({self.high})")
        super().__post_init__()

    def process(self) -> UniformDelay:
        return UniformDelay(self.low, self.high)


@dataclass
class TruncatedPoissonDelayConfig(DelayConfig):
    """Poisson(rate) truncated to {0, ..., max_delay} (the paper's Section 4.2).

    Attributes:
        rate: the Poisson rate μ.
        max_delay: Δmax, the truncation.
    """

    kind: str = "truncated_poisson"
    step_fields: ClassVar[tuple[str, ...]] = ("max_delay",)
    rate: float = MISSING
    max_delay: int = MISSING  # Δmax itself (shadows the base's property)

    def process(self) -> TruncatedPoissonDelay:
        return TruncatedPoissonDelay(self.rate, self.max_delay)


@dataclass
class LogNormalDelayConfig(DelayConfig):
    """Quantised log-normal delays capped at ``cap`` (long-tailed, Appendix A.2).

    Attributes:
        mu, sigma: the parameters of the log-normal, in steps.
        cap: the largest delay, in steps (Δmax).
    """

    kind: str = "lognormal"
    step_fields: ClassVar[tuple[str, ...]] = ("cap",)
    mu: float = MISSING
    sigma: float = MISSING
    cap: int = MISSING

    def process(self) -> LogNormalDelay:
        return LogNormalDelay(self.mu, self.sigma, self.cap)


#: each delay kind's schema: the one place a kind is dispatched
DELAY_CONFIGS: dict[str, type[DelayConfig]] = {
    schema.kind: schema for schema in (NoDelayConfig, ConstantDelayConfig, UniformDelayConfig,
                                       TruncatedPoissonDelayConfig, LogNormalDelayConfig)
}


# --- the train recipe --------------------------------------------------------------------

LOGGERS = ("csv", "tensorboard", "wandb", "none")
DEVICES = ("cpu", "cuda", "auto")


@dataclass
class TrainConfig:
    """The train recipe's keys and their defaults: the paper's Table 4 and BPQL's code.

    ``configs/train.yaml`` picks the groups and the embedded default (``experiment:
    quick``, the README's main job); ``experiment=paper`` restores the full protocol.

    Attributes:
        env: the task (``configs/env``).
        seed: the run's seed: networks, envs, delays, replay and noise derive from it.
        total_frames: environment steps to train for.
        batch_size: transitions per update.
        buffer_size: the replay buffer's capacity, in transitions.
        gamma: the discount γ.
        lr: Adam's learning rate, for every network and the temperature.
        hidden: the hidden layer widths of every network.
        eval_every: environment steps between evaluations.
        eval_episodes: deterministic episodes per evaluation.
        checkpoint_every: environment steps between checkpoints (a segment's length).
        threads: torch's intra-op threads.
        wandb_project: the project a ``logger: wandb`` run logs to.
        resume: go on from a checkpoint the run folder holds (false: refuse it).
        progress: a progress bar on stderr.
        runs_root: the folder run folders go under.
        run_dir: the run's folder.
        variants: named sets of values that a benchmark experiment's interpolations pick
            from, by ``variant`` (bookkeeping; no effect on training by itself).
        action_delay: random action delays too (a delay process's values, e.g.
            ``action_delay={kind:uniform,low:0,high:2}``), applied nearer the environment
            than the observation delay, so that x_t holds the sent actions; null: none. The
            default ``run_dir`` does not name it: give runs that differ in it their own.
    """

    algo: Any = MISSING  # one of LEARNERS, chosen by the algo file's schema
    env: EnvConfig = MISSING
    delay: Any = MISSING  # one of DELAY_CONFIGS, chosen by the delay file's schema
    seed: int = 0
    seeds: list[int] | None = None  # [0,1,2,...]: those seeds in one process, each its own run
    total_frames: int = 1_000_000
    frames_per_batch: int = 50  # BPQL's update_every: 50 steps, then 50 updates
    init_random_frames: int = 10_000  # BPQL's start_step: uniform random actions before
    update_after: int = 1000  # BPQL's update_after
    utd_ratio: int = 1  # updates per collected frame
    batch_size: int = 256
    buffer_size: int = 1_000_000
    gamma: float = 0.99
    lr: float = 3.0e-4
    tau: float = 0.005  # soft update: target <- 0.995 target + 0.005 online
    # The SAC family's learner choices, for every agent alike. BPQL's code's, not Table 4's
    # nor TorchRL's: they measured faster (the learner-choice ablation, BENCHMARKS.md). The paper's
    # Table 4 with TorchRL's conventions: init=default alpha_init=0.2
    # temperature_loss=log_alpha update_order=joint.
    alpha_init: float = 1.0  # Table 4: 0.2; BPQL's code: 1 (log α = 0)
    fixed_alpha: bool = False  # true: α stays alpha_init (DC/AC's code: 0.2, fixed)
    #: alpha: BPQL code's -α (log π + H̄) | log_alpha: TorchRL's -log α (log π + H̄)
    temperature_loss: str = "alpha"
    init: str = "orthogonal"  # orthogonal: BPQL code's, zero biases | default: PyTorch's
    #: sequential: critic step, then actor and α | joint: one summed step | null: the
    #: agent's own default (the first of its update_orders: sequential for the library's)
    update_order: str | None = None
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    eval_every: int = 5000
    eval_episodes: int = 5
    checkpoint_every: int = 5000
    threads: int = 1
    device: str = "cpu"  # cpu | cuda | auto: policy, replay, losses (the simulator: CPU)
    #: true: the conservative agent simulates and checks every arrival even where no state
    #: can be late (Proposition 3.1 measured)
    check_arrivals: bool = False
    #: random action delays too, applied before the observation delay (nearer the env): a
    #: delay process's values, as a configs/delay file holds them, e.g.
    #: action_delay={kind:uniform,low:0,high:2}; null: none
    action_delay: Any = None
    logger: str = "csv"  # csv | tensorboard | wandb | none
    wandb_project: str = "torchrl_delay"
    resume: bool = True
    progress: bool = True
    runs_root: str = "runs"
    run_dir: str = "${runs_root}/${algo.name}/${env.name}/${delay.name}/seed${seed}"
    #: a benchmark's bookkeeping, no effect on training: the name of a variant, and named sets
    #: of values that an experiment's interpolations pick from (bench_sample_efficiency)
    variant: str | None = None
    variants: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo.delayed and self.delay.kind == "none":
            fail("delay.kind", "none", f"a delay process: algo {self.algo.name!r} is a "
                  "delayed agent")
        for key in ("total_frames", "frames_per_batch", "batch_size", "buffer_size",
                    "eval_every", "eval_episodes", "checkpoint_every", "threads"):
            check_int(key, getattr(self, key), 1)
        for key in ("init_random_frames", "update_after", "utd_ratio", "seed"):
            check_int(key, getattr(self, key), 0)
        for key in ("total_frames", "eval_every", "checkpoint_every"):
            if getattr(self, key) % self.frames_per_batch:
                fail(key, getattr(self, key),
                      f"a multiple of frames_per_batch ({self.frames_per_batch})")
        if not 0 < self.gamma <= 1:
            fail("gamma", self.gamma, "a number in (0, 1]")
        if not 0 < self.tau <= 1:
            fail("tau", self.tau, "a number in (0, 1] (the soft update 1 - polyak)")
        for key in ("lr", "alpha_init"):
            if getattr(self, key) <= 0:
                fail(key, getattr(self, key), "a number > 0")
        for key, allowed in (("temperature_loss", TEMPERATURE_LOSSES), ("init", INIT_SCHEMES),
                             ("logger", LOGGERS)):
            check_choice(key, getattr(self, key), allowed)
        orders = type(self.algo).update_orders
        if self.update_order is None:
            self.update_order = orders[0]
        check_choice("update_order", self.update_order, orders)
        resolve_device(self.device)
        seeds = self.seeds
        if seeds is not None and (not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds)):
            fail("seeds", seeds, "null (one run, seed=...) or a non-empty list of distinct "
                  "integers >= 0 (those seeds in one process)")
        if not self.hidden or min(self.hidden) <= 0:
            fail("hidden", self.hidden, "a non-empty list of positive integers")
        if self.batch_size > self.buffer_size:
            fail("batch_size", self.batch_size, f"at most buffer_size ({self.buffer_size}): "
                  "a batch is drawn from the stored transitions")
        self._check_delay_fits_episode()
        self._check_updates_happen()
        self._check_action_delay()
        self.algo.check_delay(self.delay.process())
        package = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(self.logger)
        if package is not None and importlib.util.find_spec(package) is None:
            raise ConfigError(
                f"logger: {self.logger!r} needs the {package} package, which is not installed "
                f"(pip install -e .[{package}]); or use logger=csv"
            )


    def _check_delay_fits_episode(self) -> None:
        """A delayed agent learns only from steps t >= Δmax of an episode (x_t needs
        s_{t-Δmax}): a Δmax of the episode's length or more leaves none, and its queues
        (Δmax states of x_t, whose size grows with Δmax) would be sized for nothing."""
        if not self.algo.delayed or self.delay.kind == "none":
            return
        delta = self.delay.max_delay
        if delta >= self.env.max_episode_steps:
            fail("delay", f"{self.delay.name} (Δmax {delta})",
                  f"Δmax below env.max_episode_steps ({self.env.max_episode_steps}): the "
                  "agent learns from the steps t >= Δmax of an episode, and this leaves none")
        if delta >= self.checkpoint_every:
            fail("delay", f"{self.delay.name} (Δmax {delta})",
                  f"Δmax below checkpoint_every ({self.checkpoint_every}): every segment of "
                  "checkpoint_every frames starts new episodes, and the agent learns from "
                  "the steps t >= Δmax of an episode, so this leaves none")

    def _check_action_delay(self) -> None:
        """``action_delay`` as a checked :class:`DelayConfig` (None: no action delay)."""
        values = self.action_delay
        if values is None:
            return
        if not isinstance(values, Mapping) or "kind" not in values:
            fail("action_delay", values, "null, or a delay process's values with its kind, "
                 "e.g. {kind:uniform,low:0,high:2} (the kinds of configs/delay)")
        try:
            config = delay_config({"name": str(values["kind"]), **values})
        except ConfigError as error:
            text = str(error).replace("delay.", "action_delay.")
            raise ConfigError(text if text.startswith("action_delay")
                              else f"action_delay: {text}") from None
        self.action_delay = None if config.kind == "none" else config

    def _check_updates_happen(self) -> None:
        """A learning agent's run that would finish with no update is refused: updates start
        once ``update_after`` frames are collected and ``batch_size`` transitions stored,
        and a run stores at most ``total_frames`` (and ``buffer_size``) of them."""
        if not self.algo.learns:  # the random agent never updates
            return
        if self.utd_ratio == 0:
            fail("utd_ratio", 0, f"an integer >= 1 for a learning agent (algo "
                 f"{self.algo.name!r}): 0 makes no update")
        if self.update_after > self.total_frames:
            fail("update_after", self.update_after, f"at most total_frames "
                 f"({self.total_frames}): updates start after update_after frames")
        if self.batch_size > self.total_frames:
            fail("batch_size", self.batch_size, f"at most total_frames ({self.total_frames}):"
                 " a run stores at most one transition per frame, and updates start once "
                 "batch_size are stored")


    @property
    def max_delay(self) -> int:
        """Δmax the agent works with: the delay's maximum under a delayed view, 0 without one
        (the causal replay's delay, the run's record)."""
        return self.delay.max_delay if self.algo.delayed else 0

    def build_context(self, env) -> BuildContext:
        """What the agent's ``build`` reads: ``env`` (its specs and device), Δmax and the
        learner choices of this config."""
        return BuildContext(
            env=env, max_delay=self.max_delay, hidden=tuple(self.hidden), gamma=self.gamma,
            tau=self.tau, lr=self.lr, init=self.init, alpha_init=self.alpha_init,
            fixed_alpha=self.fixed_alpha, temperature_loss=self.temperature_loss,
            update_order=self.update_order, batch_size=self.batch_size,
            buffer_size=self.buffer_size)

    def record(self) -> dict:
        """The plain config this one was validated from (with ``update_order`` resolved):
        what a run writes as ``config.json`` and compares on resume."""
        if "_record" not in self.__dict__:  # made by hand, not from values
            return OmegaConf.to_container(OmegaConf.structured(self), resolve=True)
        return copy.deepcopy(self.__dict__["_record"])

    def replaced(self, **values: Any) -> TrainConfig:
        """A copy with ``values`` changed (``seed=``, ``run_dir=``), validated."""
        return train_config({**self.record(), **values})


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda`` (the current CUDA device) or ``auto`` (CUDA when there is one)."""
    check_choice("device", name, DEVICES)
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        fail("device", "cuda", "cpu or auto: torch sees no CUDA device here "
              f"(torch {torch.__version__}, CUDA build: {torch.version.cuda is not None})")
    return torch.device(name)


# --- plain dicts (a composed config, a saved one) -----------------------------------------

#: keys added to the train config after runs were saved without them, with the value that
#: reproduces those runs (what the code did before the key existed)
ADDED_KEYS = {"init": "default", "temperature_loss": "log_alpha", "update_order": "joint",
              "device": "cpu", "seeds": None, "check_arrivals": False, "fixed_alpha": False,
              "action_delay": None}


def load_record(cfg: Mapping) -> dict:
    """A saved (or composed) config in today's keys: the one loader of old records. Fills in
    `ADDED_KEYS` where a saved config lacks them and names the agent's class
    ``algo.learner`` where a record calls it ``algo.loss``."""
    cfg = {**ADDED_KEYS, **cfg}
    algo = cfg.get("algo")
    if isinstance(algo, Mapping) and "loss" in algo:
        algo = {key: value for key, value in algo.items() if key != "loss"}
        cfg["algo"] = {"learner": cfg["algo"]["loss"], **algo}
    return cfg


def _typed(schema: type, values: Mapping, where: str) -> Any:
    """``values`` typed and checked by ``schema``: an instance of it."""
    try:
        return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), values))
    except OmegaConfBaseException as error:  # a type OmegaConf cannot convert, an unknown key
        key = f"{where}{error.full_key}" if error.full_key else where.rstrip(".")
        raise ConfigError(f"{key}: {error.msg.splitlines()[0]}") from None


def delay_config(delay: Mapping) -> DelayConfig:
    """The [`DelayConfig`][torchrl_delay.training.config.DelayConfig] of a delay config's values
    (its ``kind`` picks the schema)."""
    kind = delay.get("kind")
    if kind not in DELAY_CONFIGS:
        fail("delay.kind", kind, ", ".join(DELAY_CONFIGS))
    return _typed(DELAY_CONFIGS[kind], delay, "delay.")


def delay_process(delay: Mapping) -> DelayProcess | None:
    """The [`DelayProcess`][torchrl_delay.delays.DelayProcess] of a delay config (None: no
    delay)."""
    return delay_config(delay).process()


def max_delay_of(delay: Mapping) -> int:
    """Δmax of a delay config (the conservative agent's Δ, and the causal replay delay): the
    process's own maximum."""
    return delay_config(delay).max_delay


#: fields that every saved algo config held while one schema served all agents, with the
#: value each had for the agents it did not belong to; a saved config of another agent that
#: holds this value loads without it
SHARED_ALGO_DEFAULTS = {"dcac_target": "paper", "belief_width": 256, "belief_heads": 1,
                        "belief_layers": 3, "belief_dropout": 0.1, "kl_every": 1000}


_ABSENT = object()


def algo_values(algo: Mapping, schema: type[AlgoConfig]) -> dict:
    """``algo`` without the fields of `SHARED_ALGO_DEFAULTS` that ``schema`` lacks and
    that hold their old default (a config saved before each agent had its own schema)."""
    own = {f.name for f in dataclasses.fields(schema)}
    return {key: value for key, value in algo.items()
            if key in own or SHARED_ALGO_DEFAULTS.get(key, _ABSENT) != value}


def train_config(cfg: Mapping) -> TrainConfig:
    """A train config's values as a checked
    [`TrainConfig`][torchrl_delay.training.config.TrainConfig]: its algo's ``learner`` picks the
    agent's schema (`LEARNERS`), its delay's ``kind`` the delay's. The values it was made from
    are its [`record`][torchrl_delay.training.config.TrainConfig.record]."""
    cfg = load_record(cfg)
    delay, algo = cfg.get("delay"), cfg.get("algo")
    kind = delay.get("kind") if isinstance(delay, Mapping) else None
    if kind not in DELAY_CONFIGS:
        fail("delay.kind", kind, ", ".join(DELAY_CONFIGS))
    if not isinstance(algo, Mapping):
        fail("algo", algo, "an algo config (algo=<name>)")
    learner = learner_schema(algo)
    schema = OmegaConf.structured(TrainConfig)
    schema.delay = OmegaConf.structured(DELAY_CONFIGS[kind])
    schema.algo = OmegaConf.structured(learner)
    values = {**cfg, "algo": algo_values(algo, learner)}
    try:
        train = OmegaConf.to_object(OmegaConf.merge(schema, values))
    except OmegaConfBaseException as error:  # a type OmegaConf cannot convert, an unknown key
        raise ConfigError(f"{error.full_key}: {error.msg.splitlines()[0]}") from None
    # every field of the agent's config, those its file leaves at their defaults included
    fields = {f.name: getattr(train.algo, f.name) for f in dataclasses.fields(train.algo)}
    record = copy.deepcopy(dict(cfg))
    record["algo"] = {**OmegaConf.to_container(OmegaConf.create(fields)), **record["algo"]}
    train.__dict__["_record"] = {**record, "update_order": train.update_order}
    return train


def validate(cfg: Mapping | TrainConfig) -> TrainConfig:
    """Checks a composed (or saved) train config; returns it typed, as a
    [`TrainConfig`][torchrl_delay.training.config.TrainConfig] (the one object the loop and the
    builders read). A ``TrainConfig`` is returned as it is: it was checked when it was made."""
    if isinstance(cfg, TrainConfig):
        return cfg
    return train_config(cfg)


def _register(store: ConfigStore) -> None:
    store.store(name="train_schema", node=TrainConfig)
    store.store(group="env", name="schema", node=EnvConfig)
    for kind, schema in DELAY_CONFIGS.items():
        store.store(group="delay", name=f"schema_{kind}", node=schema)


_register(ConfigStore.instance())
