"""Builds what a train config names: the delayed env, the actor, the critic and the loss."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymEnv, TransformedEnv
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule, SACLoss

from torchrl_delay.agents import conservative_agent, constant_delay_agent, normal_agent
from torchrl_delay.delays import (
    ConstantDelay,
    DelayProcess,
    LogNormalDelay,
    TruncatedPoissonDelay,
    UniformDelay,
)
from torchrl_delay.models import make_actor, make_qvalue
from torchrl_delay.objectives import BPQLLoss
from torchrl_delay.training.config import Algorithm, max_delay_of
from torchrl_delay.transforms import DelayedObservation

__all__ = ["delay_process", "delay_transform", "make_env", "make_loss", "seed_env", "transforms_of"]


def delay_process(delay: Mapping) -> DelayProcess | None:
    """The :class:`~torchrl_delay.delays.DelayProcess` of a delay config (None: no delay)."""
    kind = delay["kind"]
    if kind == "none":
        return None
    if kind == "constant":
        return ConstantDelay(delay["value"])
    if kind == "uniform":
        return UniformDelay(delay["low"], delay["high"])
    if kind == "truncated_poisson":
        return TruncatedPoissonDelay(delay["rate"], delay["max_delay"])
    return LogNormalDelay(delay["mu"], delay["sigma"], delay["cap"])


def make_env(
    cfg: Mapping, algo: Algorithm, seed: int, render_mode: str | None = None
) -> TransformedEnv:
    """The gymnasium task, in float32, with the agent's view of the delays on top."""
    kwargs = {"render_mode": render_mode} if render_mode else {}
    base = GymEnv(
        cfg["env"]["id"], max_episode_steps=cfg["env"].get("max_episode_steps"), **kwargs
    )
    env = TransformedEnv(base, DoubleToFloat())
    transform = delay_transform(cfg["delay"], algo)
    if transform is not None:
        env.append_transform(transform)
    seed_env(env, seed)
    return env


def delay_transform(delay: Mapping, algo: Algorithm) -> DelayedObservation | None:
    if algo.view == "none":
        return None
    if algo.view == "constant":
        return constant_delay_agent(max_delay_of(delay))
    if algo.view == "normal":
        return normal_agent(delay_process(delay))
    return conservative_agent(delay_process(delay))


def seed_env(env: EnvBase, seed: int) -> None:
    """Seeds the base env and the delay transform (TorchRL does not seed transforms)."""
    env.set_seed(seed)
    for t in transforms_of(env):
        if isinstance(t, DelayedObservation):
            t.set_seed(seed + 1)


def transforms_of(env: EnvBase) -> list:
    """The transforms of a TransformedEnv, as a list (one transform is not a Compose)."""
    transform = getattr(env, "transform", None)
    if transform is None:
        return []
    return list(transform) if isinstance(transform, Compose) else [transform]


def _features(env: EnvBase, key: str) -> int:
    return env.observation_spec[key].shape[-1]


def make_loss(cfg: Mapping, algo: Algorithm, env: EnvBase) -> tuple[ProbabilisticActor, LossModule]:
    """The actor and the loss module (SACLoss or BPQLLoss) of the algorithm."""
    hidden = list(cfg["hidden"])
    action_spec = env.full_action_spec[env.action_key]
    actor = make_actor(algo.actor_key, _features(env, algo.actor_key), action_spec, hidden)
    critic_in = _features(env, algo.critic_key) + action_spec.shape[-1]
    critic = make_qvalue([algo.critic_key], critic_in, hidden)
    with torch.no_grad():  # materialise the modules' shapes on a real input
        actor(env.fake_tensordict())
    kwargs = {"alpha_init": cfg["alpha_init"], "action_spec": action_spec}
    if algo.loss == "bpql":
        loss = BPQLLoss(actor, critic, **kwargs)
    else:
        loss = SACLoss(actor, critic, num_qvalue_nets=2, loss_function="l2", **kwargs)
    loss.make_value_estimator(gamma=cfg["gamma"])
    return actor, loss
