"""Everything an agent written outside the library needs, from one module.

An agent is one file: a dataclass that subclasses [`AlgoConfig`][torchrl_delay.plugin.AlgoConfig],
registered with [`register_learner`][torchrl_delay.plugin.register_learner], whose ``build`` takes
a [`BuildContext`][torchrl_delay.plugin.BuildContext] and returns a
[`Learner`][torchrl_delay.plugin.Learner]. A stock TorchRL loss needs no subclass:
[`Learner.of_loss`][torchrl_delay.learners.base.Learner.of_loss] wraps it (its ``forward``, the sum
of its ``loss_*`` terms, one Adam step, TorchRL's ``SoftUpdate``). The contract is
``docs/plugins.md``.

Examples:
    A conservative agent on TorchRL's own ``TD3Loss``, built by hand from a context:

    >>> from torchrl.envs import TransformedEnv
    >>> from torchrl.objectives import TD3Loss
    >>> from torchrl_delay import UniformDelay, conservative_agent
    >>> from torchrl_delay.plugin import BuildContext, Learner, deterministic_actor, make_qvalue
    >>> from torchrl_delay.testing import StepIndexEnv
    >>> env = TransformedEnv(StepIndexEnv(), conservative_agent(UniformDelay(1, 3)))
    >>> context = BuildContext(env, max_delay=3, hidden=(16,))
    >>> actor = deterministic_actor(context, "augmented_state")  # x_t, as the critic
    >>> critic = make_qvalue(["augmented_state"], context.features("augmented_state") + 1,
    ...                      hidden=(16,))
    >>> loss = TD3Loss(actor, critic, action_spec=context.action_spec)
    >>> loss.make_value_estimator(gamma=context.gamma)
    >>> learner = Learner.of_loss(loss, context, actor)
    >>> learner.update_orders  # TD3Loss has no split terms: one joint step
    ('joint',)
    >>> learner.check_round_trip(env, "td3")  # it runs on the env's entries, and resumes
"""

from __future__ import annotations

from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, TanhModule

from torchrl_delay.checks import ConfigError, check_choice, check_int, fail
from torchrl_delay.learners.base import (
    UPDATE_ORDERS,
    AlgoConfig,
    Learner,
    initialised,
    sac_family_kwargs,
)
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.learners.registry import register_learner
from torchrl_delay.learners.sac import tanh_gaussian_actor, twin_critic_loss
from torchrl_delay.models import FastTanhActor, make_actor, make_qvalue, make_value
from torchrl_delay.objectives.initialisation import initialise_
from torchrl_delay.transforms._common import transforms_of
from torchrl_delay.views import VIEWS

__all__ = ["UPDATE_ORDERS", "VIEWS", "AlgoConfig", "BuildContext", "ConfigError",
           "FastTanhActor", "Learner", "check_choice", "check_int", "deterministic_actor",
           "fail", "initialise_", "initialised", "make_actor", "make_qvalue", "make_value",
           "register_learner", "sac_family_kwargs", "tanh_gaussian_actor", "transforms_of",
           "twin_critic_loss"]


def deterministic_actor(context: BuildContext, key: str) -> TensorDictSequential:
    """μ(``key``): an MLP of ``context.hidden`` widths, squashed into the action bounds by
    TorchRL's ``TanhModule`` (the actor of TD3 and DDPG), on the env's device."""
    spec = context.action_spec
    low, high = spec.space.low.to(context.device), spec.space.high.to(context.device)
    return TensorDictSequential(
        TensorDictModule(MLP(in_features=context.features(key), out_features=spec.shape[-1],
                             num_cells=list(context.hidden), activation_class=nn.ReLU),
                         in_keys=[key], out_keys=["action_raw"]),
        TanhModule(in_keys=["action_raw"], out_keys=["action"], low=low, high=high),
    ).to(context.device)
