"""Builds what a train config names: the delayed env, the replay buffer, the learner.

Each takes the validated [`TrainConfig`][torchrl_delay.training.config.TrainConfig]; what is the
agent's own (extra transforms, its buffer, its networks and losses) its config class
builds (`torchrl_delay.learners`).
"""

from __future__ import annotations

import torch
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import (
    CatTensors,
    DoubleToFloat,
    DTypeCastTransform,
    EnvBase,
    GymEnv,
    TransformedEnv,
)

from torchrl_delay.checks import ConfigError, fail
from torchrl_delay.learners import AlgoConfig, Learner
from torchrl_delay.policy_keys import check_policy_keys
from torchrl_delay.training.config import TrainConfig
from torchrl_delay.transforms import DelayedAction, DelayedObservation
from torchrl_delay.transforms._common import transforms_of
from torchrl_delay.views import AGED_STATE_KEY, VIEWS

__all__ = [
    "AGED_STATE_KEY",
    "Learner",
    "append_policy_inputs",
    "delay_transform",
    "make_env",
    "make_learner",
    "make_replay_buffer",
    "seed_env",
    "transforms_of",
]


def make_env(
    train: TrainConfig, seed: int, render_mode: str | None = None,
    device: torch.device | str = "cpu",
) -> TransformedEnv:
    """The gymnasium task, in float32, with the agent's view of the delays on top.

    The simulator steps on the CPU; its outputs are put on ``device``, where the delay
    transforms keep their queues and the policy acts.
    """
    kwargs = {"render_mode": render_mode} if render_mode else {}
    base = GymEnv(train.env.id, max_episode_steps=train.env.max_episode_steps, device=device,
                  **kwargs)
    env = TransformedEnv(base, DoubleToFloat())
    if train.action_delay is not None:  # before the observation delay: it sees sent actions
        env.append_transform(DelayedAction(train.action_delay.process()))
    transform = delay_transform(train)
    if transform is not None:
        env.append_transform(transform)
        train.algo.add_transforms(env, transform.max_delay)
    append_policy_inputs(env, train.algo)
    seed_env(env, seed)
    return env


def append_policy_inputs(env: TransformedEnv, algo: AlgoConfig) -> TransformedEnv:
    """The inputs a policy reads beyond the view's own entries (x_t with its age appended),
    from TorchRL's own transforms; shared by the simulated env and a live link's."""
    if algo.actor_key == AGED_STATE_KEY:
        env.append_transform(DTypeCastTransform(torch.long, torch.float32, in_keys=["state_age"],
                                                out_keys=["state_age_float"]))
        env.append_transform(CatTensors(["augmented_state", "state_age_float"], AGED_STATE_KEY,
                                        del_keys=False, sort=False))
    return env


def delay_transform(train: TrainConfig) -> DelayedObservation | None:
    """The agent's view of the delays: the transform its ``algo.view`` names
    ([`VIEWS`][torchrl_delay.views.VIEWS]).

    ``train.check_arrivals``: the conservative view simulates every arrival and checks each
    due state's
    ([`DelayedObservation`][torchrl_delay.transforms.observation_delay.DelayedObservation]'s
    ``check_arrivals=True``; it does anyway where a state can be late)."""
    return VIEWS[train.algo.view].build(train.delay.process(), train.algo, train.check_arrivals)


def make_replay_buffer(train: TrainConfig, env: EnvBase) -> TensorDictReplayBuffer:
    """The buffer the agent's updates sample from (its config's
    [`replay_buffer`][torchrl_delay.learners.base.AlgoConfig.replay_buffer]), on ``env``'s
    device."""
    return train.algo.replay_buffer(train.build_context(env))


def make_learner(train: TrainConfig, env: EnvBase) -> Learner | None:
    """The agent's actor, acting policy and losses, on the env's device (None: no learner),
    checked: it supports the run's update order and its checkpoint loads back."""
    learner = train.algo.build(train.build_context(env))
    if learner is None:
        return None
    name = train.algo.learner
    if train.update_order not in learner.update_orders:
        fail("update_order", train.update_order, f"{', '.join(learner.update_orders)} for "
             f"algo.learner {name!r}: its {type(learner.loss).__name__} has no critic_terms and "
             "actor_terms for a critic-first step")
    try:  # what acts must read only what has arrived, whatever the config's keys say
        check_policy_keys(learner.policy, env)
    except ValueError as error:
        raise ConfigError(f"algo.learner: {name!r}'s acting policy: {error}") from None
    # a loss on transitions is tried on a batch of the env's entries; one on slices is not
    transitions = type(train.algo).replay_buffer is AlgoConfig.replay_buffer
    learner.check_round_trip(env, name, forward=transitions)
    return learner


def seed_env(env: EnvBase, seed: int) -> None:
    """Seeds the base env and the delay transforms (``env.set_seed`` seeds each from the
    seed and its place), then the observation delay with ``seed + 1``, as runs always
    have."""
    env.set_seed(seed)
    for t in transforms_of(env):
        if isinstance(t, DelayedObservation):
            t.set_seed(seed + 1)
