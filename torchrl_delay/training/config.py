"""The train recipe's configuration: the agents it knows and the checks made at start.

A configuration is what Hydra composes from ``configs/`` (one file per algorithm,
environment and delay process); :func:`validate` refuses a bad one before anything is
built, with a message naming the key and the allowed values.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from torchrl_delay.delays import (
    ConstantDelay,
    DelayProcess,
    LogNormalDelay,
    TruncatedPoissonDelay,
    UniformDelay,
)
from torchrl_delay.objectives.initialisation import INIT_SCHEMES
from torchrl_delay.objectives.sac_family import TEMPERATURE_LOSSES

__all__ = ["ADDED_KEYS", "ALGORITHMS", "DELAY_KINDS", "DELAY_PROCESSES", "Algorithm",
           "ConfigError", "complete", "delay_process", "max_delay_of", "resolve_device",
           "validate"]


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Algorithm:
    """What an agent is made of.

    Attributes:
        view: how delayed states are used: ``"none"`` (no delay at all), ``"normal"``
            (Definition 1: in generation order, one new state a step), ``"latest"`` (the
            newest arrived state), ``"freeze"`` (Appendix A.1), ``"conservative"``
            (s_{t-Δmax} under the random delays) or ``"constant"`` (the constant-delay MDP,
            Δ = Δmax).
        loss: ``"sac"``, ``"bpql"``, ``"delayed_sac"`` (SAC on the original state, a
            dynamics model, and a policy acting on the predicted state) or ``"none"``.
        actor_key: what the policy reads. ``"augmented_state_with_age"`` is x_t with the
            age t - u appended (the variable-length views).
        critic_key: what the critic reads (with the action).
        freeze_length: the freeze view's maximum augmented-state length, in actions.
        max_delay_quantile: the conservative view's pseudo-maximum (Appendix A.2): Δ is
            this quantile of the delay process, and a late state reuses the last one.
    """

    view: str
    loss: str
    actor_key: str
    critic_key: str
    freeze_length: int | None = None
    max_delay_quantile: float | None = None


#: The agents of the paper, as ``configs/algo/*.yaml`` define them (for reference and tests).
ALGORITHMS: dict[str, Algorithm] = {
    "sac": Algorithm("none", "sac", "observation", "observation"),
    "normal_sac": Algorithm("normal", "sac", "observation", "observation"),
    "conservative_sac": Algorithm("conservative", "sac", "augmented_state", "augmented_state"),
    "bpql": Algorithm("constant", "bpql", "augmented_state", "true_observation"),
    "conservative_bpql": Algorithm("conservative", "bpql", "augmented_state", "true_observation"),
    "random": Algorithm("none", "none", "observation", "observation"),
    "freeze_bpql": Algorithm("freeze", "bpql", "augmented_state_with_age", "true_observation",
                             freeze_length=3),
    "state_augmentation_mlp": Algorithm("latest", "bpql", "augmented_state_with_age",
                                        "true_observation"),
    "normal_bpql": Algorithm("normal", "bpql", "augmented_state_with_age", "true_observation"),
    "delayed_sac_normal": Algorithm("normal", "delayed_sac", "augmented_state",
                                    "true_observation"),
    "delayed_sac_conservative": Algorithm("conservative", "delayed_sac", "augmented_state",
                                          "true_observation"),
    "conservative_bpql_quantile": Algorithm("conservative", "bpql", "augmented_state",
                                            "true_observation", max_delay_quantile=0.95),
}
VIEWS = ("none", "normal", "latest", "freeze", "conservative", "constant")
LOSSES = ("sac", "bpql", "delayed_sac", "none")
_VARIABLE = ("observation", "augmented_state", "augmented_state_with_age", "true_observation")
VIEW_KEYS = {
    "none": ("observation",),
    "normal": _VARIABLE,
    "latest": _VARIABLE,
    "freeze": _VARIABLE,
    "conservative": ("observation", "augmented_state", "true_observation"),
    "constant": ("observation", "augmented_state", "true_observation"),
}
#: each delay kind's process and the config fields it takes, in its constructor's order: the
#: one place a delay kind is dispatched (the process then knows its own Δmax)
DELAY_PROCESSES: dict[str, tuple[type[DelayProcess], tuple[str, ...]]] = {
    "constant": (ConstantDelay, ("value",)),
    "uniform": (UniformDelay, ("low", "high")),
    "truncated_poisson": (TruncatedPoissonDelay, ("rate", "max_delay")),
    "lognormal": (LogNormalDelay, ("mu", "sigma", "cap")),
}
DELAY_KINDS = ("none", *DELAY_PROCESSES)
LOGGERS = ("csv", "tensorboard", "wandb", "none")
UPDATE_ORDERS = ("joint", "sequential")
ENV_IDS = (
    "Ant-v5",
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Humanoid-v5",
    "InvertedPendulum-v5",
    "Pendulum-v1",
)


DEVICES = ("cpu", "cuda", "auto")
#: keys added to the train config after runs were saved without them, with the value that
#: reproduces those runs (what the code did before the key existed)
ADDED_KEYS = {"init": "default", "temperature_loss": "log_alpha", "update_order": "joint",
              "device": "cpu", "seeds": None, "check_arrivals": False}


def complete(cfg: Mapping) -> dict:
    """``cfg`` with :data:`ADDED_KEYS` filled in where a saved config lacks them."""
    return {**ADDED_KEYS, **cfg}


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda`` (the current CUDA device) or ``auto`` (CUDA when there is one)."""
    if name not in DEVICES:
        _fail("device", name, ", ".join(DEVICES))
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        _fail("device", "cuda", "cpu or auto: torch sees no CUDA device here "
              f"(torch {torch.__version__}, CUDA build: {torch.version.cuda is not None})")
    return torch.device(name)


def _fail(key: str, got: Any, allowed: str) -> None:
    raise ConfigError(f"{key}: got {got!r}; allowed: {allowed}")


def _positive_int(cfg: Mapping, key: str, zero_ok: bool = False) -> int:
    value = cfg[key]
    low = 0 if zero_ok else 1
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        _fail(key, value, f"an integer >= {low}")
    return value


def _number(cfg: Mapping, key: str, allowed: str) -> float:
    value = cfg[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(key, value, allowed)
    return value


def delay_process(delay: Mapping) -> DelayProcess | None:
    """The :class:`~torchrl_delay.delays.DelayProcess` of a delay config (None: no delay)."""
    if delay["kind"] == "none":
        return None
    process, fields = DELAY_PROCESSES[delay["kind"]]
    return process(*(delay[field] for field in fields))


def max_delay_of(delay: Mapping) -> int:
    """Δmax of a delay config (the conservative agent's Δ, and the causal replay delay): the
    process's own maximum."""
    process = delay_process(delay)
    return 0 if process is None else int(process.max_delay)


def _validate_delay(delay: Mapping) -> None:
    kind = delay.get("kind")
    if kind not in DELAY_KINDS:
        _fail("delay.kind", kind, ", ".join(DELAY_KINDS))
    for field in DELAY_PROCESSES.get(kind, (None, ()))[1]:
        if field not in delay:
            raise ConfigError(f"delay.{field}: missing for delay.kind={kind!r}")
    for field in ("value", "low", "high", "max_delay", "cap"):
        if field in delay and (not isinstance(delay[field], int) or delay[field] < 0):
            _fail(f"delay.{field}", delay[field], "an integer >= 0 (Δmax < 0 is not a delay)")
    if kind == "uniform" and delay["low"] > delay["high"]:
        _fail("delay.low", delay["low"], f"an integer <= delay.high ({delay['high']})")
    try:
        delay_process(delay)  # the process checks the rest of its own arguments
    except (ValueError, TypeError) as error:
        raise ConfigError(f"delay ({kind}): {error}") from None


def _algorithm(algo: Mapping) -> Algorithm:
    for field in ("name", "view", "loss", "actor_key", "critic_key"):
        if field not in algo:
            raise ConfigError(f"algo.{field}: missing (see configs/algo/*.yaml)")
    if algo["view"] not in VIEWS:
        _fail("algo.view", algo["view"], ", ".join(VIEWS))
    if algo["loss"] not in LOSSES:
        _fail("algo.loss", algo["loss"], ", ".join(LOSSES))
    keys = VIEW_KEYS[algo["view"]]
    for field in ("actor_key", "critic_key"):
        if algo[field] not in keys:
            _fail(f"algo.{field}", algo[field], f"{', '.join(keys)} (what view {algo['view']!r} "
                  "writes)")
    if algo["actor_key"] == "true_observation":
        _fail("algo.actor_key", "true_observation", "a key the agent observes (not the true state)")
    if algo["loss"] == "delayed_sac" and (algo["actor_key"] != "augmented_state"
                                          or algo["view"] not in ("normal", "conservative")):
        _fail("algo.loss", "delayed_sac", "with view normal or conservative and actor_key "
              "augmented_state (the policy rolls the model over x_t's actions)")
    freeze_length = algo.get("freeze_length")
    if algo["view"] == "freeze":
        if isinstance(freeze_length, bool) or not isinstance(freeze_length, int) \
                or freeze_length < 0:
            _fail("algo.freeze_length", freeze_length, "an integer >= 0 (view freeze)")
    elif freeze_length is not None:
        _fail("algo.freeze_length", freeze_length, "null unless algo.view is freeze")
    quantile = algo.get("max_delay_quantile")
    if quantile is not None:
        if algo["view"] != "conservative":
            _fail("algo.max_delay_quantile", quantile, "null unless algo.view is conservative")
        if isinstance(quantile, bool) or not isinstance(quantile, int | float) \
                or not 0 < quantile < 1:
            _fail("algo.max_delay_quantile", quantile, "a number in (0, 1), or null")
    return Algorithm(algo["view"], algo["loss"], algo["actor_key"], algo["critic_key"],
                     freeze_length, quantile)


def validate(cfg: Mapping) -> Algorithm:
    """Checks a composed train config; returns its :class:`Algorithm`."""
    algo = cfg["algo"]["name"]
    spec = _algorithm(cfg["algo"])
    env_id = cfg["env"]["id"]
    if env_id not in ENV_IDS:
        _fail("env.id", env_id, ", ".join(ENV_IDS))
    _validate_delay(cfg["delay"])
    if spec.view != "none" and cfg["delay"]["kind"] == "none":
        _fail("delay.kind", "none", f"a delay process: algo {algo!r} is a delayed agent")
    for key in ("total_frames", "frames_per_batch", "batch_size", "buffer_size",
                "eval_every", "eval_episodes", "checkpoint_every", "threads"):
        _positive_int(cfg, key)
    for key in ("init_random_frames", "update_after", "utd_ratio"):
        _positive_int(cfg, key, zero_ok=True)
    batch = cfg["frames_per_batch"]
    for key in ("total_frames", "eval_every", "checkpoint_every"):
        if cfg[key] % batch:
            _fail(key, cfg[key], f"a multiple of frames_per_batch ({batch})")
    if not 0 < _number(cfg, "gamma", "a number in (0, 1]") <= 1:
        _fail("gamma", cfg["gamma"], "a number in (0, 1]")
    if not 0 < _number(cfg, "tau", "a number in (0, 1]") <= 1:
        _fail("tau", cfg["tau"], "a number in (0, 1] (the soft update 1 - polyak)")
    for key in ("lr", "alpha_init"):
        if _number(cfg, key, "a number > 0") <= 0:
            _fail(key, cfg[key], "a number > 0")
    for key, default in (("resume", True), ("progress", True), ("check_arrivals", False)):
        if not isinstance(cfg.get(key, default), bool):
            _fail(key, cfg[key], "true or false")
    for key, allowed in (("temperature_loss", TEMPERATURE_LOSSES), ("init", INIT_SCHEMES),
                         ("update_order", UPDATE_ORDERS)):
        if cfg[key] not in allowed:
            _fail(key, cfg[key], ", ".join(allowed))
    resolve_device(cfg["device"])
    seed = cfg["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        _fail("seed", seed, "an integer >= 0")
    seeds = cfg.get("seeds")
    if seeds is not None and (
            not isinstance(seeds, list | tuple) or not seeds
            or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        _fail("seeds", seeds, "null (one run, seed=...) or a non-empty list of distinct "
              "integers >= 0 (those seeds in one process)")
    hidden = list(cfg["hidden"])
    if not hidden or any(not isinstance(w, int) or w <= 0 for w in hidden):
        _fail("hidden", hidden, "a non-empty list of positive integers")
    if cfg["logger"] not in LOGGERS:
        _fail("logger", cfg["logger"], ", ".join(LOGGERS))
    package = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(cfg["logger"])
    if package is not None and importlib.util.find_spec(package) is None:
        raise ConfigError(
            f"logger: {cfg['logger']!r} needs the {package} package, which is not installed "
            f"(pip install -e .[{package}]); or use logger=csv"
        )
    return spec
