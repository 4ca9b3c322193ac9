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

from torchrl_delay.agents import (
    conservative_agent,
    constant_delay_agent,
    latest_agent,
    normal_agent,
)
from torchrl_delay.learners import AlgoConfig, Learner
from torchrl_delay.learners.base import transforms_of
from torchrl_delay.training.config import TrainConfig
from torchrl_delay.transforms import DelayedAction, DelayedObservation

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

#: x_t with its age t - u appended, for policies on a variable-length view.
AGED_STATE_KEY = "augmented_state_with_age"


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
    """The agent's view of the delays: the transform its ``algo.view`` names.

    ``train.check_arrivals``: the conservative view simulates every arrival and checks each
    due state's
    ([`DelayedObservation`][torchrl_delay.transforms.observation_delay.DelayedObservation]'s
    ``check_arrivals=True``; it does anyway where a state can be late)."""
    algo = train.algo
    if algo.view == "none":
        return None
    if algo.view == "constant":
        return constant_delay_agent(train.delay.max_delay)
    process = train.delay.process()
    if algo.view == "normal":
        return normal_agent(process)
    if algo.view == "latest":
        return latest_agent(process, **({"info": algo.view_info} if algo.view_info else {}))
    if algo.view == "freeze":
        return DelayedObservation(process, "freeze", max_delay=algo.freeze_length)
    if algo.max_delay_quantile is not None:  # Appendix A.2's pseudo-maximum
        return conservative_agent(process, max_delay=process.quantile(algo.max_delay_quantile),
                                  late="reuse")
    return conservative_agent(process, check_arrivals=True if train.check_arrivals else None)


def make_replay_buffer(train: TrainConfig, device: torch.device) -> TensorDictReplayBuffer:
    """The buffer the agent's updates sample from (its config's
    [`replay_buffer`][torchrl_delay.learners.base.AlgoConfig.replay_buffer])."""
    return train.algo.replay_buffer(train, device)


def make_learner(train: TrainConfig, env: EnvBase) -> Learner | None:
    """The agent's actor, acting policy and losses, on the env's device (None: no learner)."""
    return train.algo.build(train, env)


def seed_env(env: EnvBase, seed: int) -> None:
    """Seeds the base env and the delay transforms (``env.set_seed`` seeds each from the
    seed and its place), then the observation delay with ``seed + 1``, as runs always
    have."""
    env.set_seed(seed)
    for t in transforms_of(env):
        if isinstance(t, DelayedObservation):
            t.set_seed(seed + 1)
