"""An agent as one config class: what it reads, how it is checked, and what it builds.

Every agent of the train recipe is a dataclass that subclasses
[`AlgoConfig`][torchrl_delay.learners.base.AlgoConfig] (the schema of its ``configs/algo`` files)
and is registered under its ``loss`` name
([`register_learner`][torchrl_delay.learners.registry.register_learner]). The base class holds what
all agents share: the view of the delays (``view``, with its ``freeze_length`` and
``max_delay_quantile``) and the keys the actor and the critic read, checked against what the view
writes. A subclass adds its own fields and checks, and
[`AlgoConfig.build`][torchrl_delay.learners.base.AlgoConfig.build] returns its
[`Learner`][torchrl_delay.learners.base.Learner]: the actor, the policy that acts, the losses, the
target updater. The recipe, the loop, the seeds code and the evaluation only call these methods;
none of them dispatches on an agent's name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import torch
from omegaconf import MISSING
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_delay.checks import check_choice, check_int, fail
from torchrl_delay.objectives import initialise_
from torchrl_delay.objectives.seed_stack import ParameterStack

if TYPE_CHECKING:  # the train config holds the agent's config, never the other way round
    from torchrl_delay.training.config import TrainConfig

__all__ = ["DCAC_STATE_KEY", "VIEWS", "VIEW_KEYS", "AlgoConfig", "Learner", "features",
           "initialised", "sac_family_kwargs", "transforms_of"]

#: how delayed states are used (``AlgoConfig.view``)
VIEWS = ("none", "normal", "latest", "freeze", "conservative", "constant")
_VARIABLE = ("observation", "augmented_state", "augmented_state_with_age", "true_observation")
#: DC/AC's x_t: the latest state, the whole action buffer, the age one-hot
DCAC_STATE_KEY = "delayed_state"
#: the keys each view writes, which the actor and the critic may read
VIEW_KEYS = {
    "none": ("observation",),
    "normal": _VARIABLE,
    "latest": (*_VARIABLE, DCAC_STATE_KEY),
    "freeze": _VARIABLE,
    "conservative": ("observation", "augmented_state", "true_observation"),
    "constant": ("observation", "augmented_state", "true_observation"),
}


@dataclass
class Learner:
    """What learns and what acts.

    Attributes:
        actor: the trained actor.
        policy: what acts in the env; it shares the actor's parameters (and the model's).
        loss: the agent's main loss. The loop sums its ``loss_*`` terms into one step
            (``update_order: joint``), or steps on ``loss.critic_terms(batch)`` and then on
            ``loss.actor_terms(batch)`` (``sequential``).
        model_loss: a second loss stepped beside the critic (delayed-SAC's dynamics model,
            VDPO's delayed policy), or None.
        updater: the target-network updater (TorchRL's ``SoftUpdate``), stepped after each
            update.
    """

    actor: TensorDictModuleBase
    policy: TensorDictModuleBase
    loss: LossModule
    model_loss: LossModule | None = None
    updater: SoftUpdate | None = None

    @property
    def _losses(self) -> dict[str, LossModule]:
        """The losses by checkpoint name."""
        named = {"loss": self.loss}
        if self.model_loss is not None:
            named["model"] = self.model_loss
        return named

    def parameter_groups(self) -> list[dict]:
        """Actor, critics, temperature (where the loss has one) and model: one Adam
        parameter group each."""
        critic = getattr(self.loss, "qvalue_network_params", None)
        if critic is None:  # state-value critics (DC/AC)
            critic = self.loss.value_network_params
        groups = [
            {"params": list(self.loss.actor_network_params.values(True, True))},
            {"params": list(critic.values(True, True))},
        ]
        if isinstance(getattr(self.loss, "log_alpha", None), torch.Tensor):
            groups.append({"params": [self.loss.log_alpha]})
        if self.model_loss is not None:
            groups.append({"params": list(self.model_loss.parameters())})
        return groups

    @property
    def in_keys(self) -> list[NestedKey]:
        """Every entry a loss reads (what the replay buffer must keep)."""
        keys = [k for loss in self._losses.values() for k in loss.in_keys]
        return list(dict.fromkeys(keys))

    @property
    def periodic_every(self) -> int:
        """Every how many updates
        [`periodic_losses`][torchrl_delay.learners.base.Learner.periodic_losses] runs a burst of as
        many steps (VDPO's KL schedule); 0: no burst."""
        return getattr(self.model_loss, "periodic_every", 0)

    def periodic_losses(self, batch) -> dict[str, torch.Tensor]:
        """One step of the burst: VDPO's KL term alone."""
        return dict(self.model_loss.kl_terms(batch).items())

    def losses(self, batch) -> dict[str, torch.Tensor]:
        out = dict(self.loss(batch).items())
        if self.model_loss is not None:
            out.update(self.model_loss(batch).items())
        return out

    def critic_losses(self, batch) -> dict[str, torch.Tensor]:
        """The critic's term (and the model's): the first half of a sequential update."""
        out = dict(self.loss.critic_terms(batch).items())
        if self.model_loss is not None:
            out.update(self.model_loss(batch).items())
        return out

    def actor_losses(self, batch) -> dict[str, torch.Tensor]:
        """The actor's and the temperature's terms, on the critic as it is now."""
        return dict(self.loss.actor_terms(batch).items())

    def state_dict(self) -> dict:
        return {name: loss.state_dict() for name, loss in self._losses.items()}

    def load_state_dict(self, state: Mapping) -> None:
        if "loss" not in state:  # a checkpoint from before the learner held several losses
            state = {"loss": state}
        for name, loss in self._losses.items():
            loss.load_state_dict(state[name])


@dataclass
class AlgoConfig:
    """What an agent is made of (the schema of ``configs/algo/*.yaml``): the fields every
    agent has. A subclass per agent adds its own and implements
    [`build`][torchrl_delay.learners.base.AlgoConfig.build].

    Attributes:
        name: the agent's name (run folders are named after it).
        view: how delayed states are used: ``"none"`` (no delay at all), ``"normal"``
            (Definition 1: in generation order, one new state a step), ``"latest"`` (the
            newest arrived state), ``"freeze"`` (Appendix A.1), ``"conservative"``
            (s_{t-Δmax} under the random delays) or ``"constant"`` (the constant-delay MDP,
            Δ = Δmax).
        loss: the registered name of the agent's class (its ``learner``).
        actor_key: what the policy reads. ``"augmented_state_with_age"`` is x_t with the
            age t - u appended (the variable-length views).
        critic_key: what the critic reads (with the action).
        freeze_length: the freeze view's maximum augmented-state length, in actions.
        max_delay_quantile: the conservative view's pseudo-maximum (Appendix A.2): Δ is
            this quantile of the delay process, and a late state reuses the last one.
        plugin: where an agent defined outside the library is registered: a module to
            import (``package.module``) or a Python file (a path, from the directory the
            recipe runs in). None for the library's own agents.
    """

    #: the ``loss`` name this class is registered under (set by each subclass)
    learner: ClassVar[str] = ""
    #: the seed stack that trains several seeds of the agent as one update
    #: ([`ParameterStack`][torchrl_delay.objectives.seed_stack.ParameterStack]'s subclass for its
    #: loss)
    seed_stack: ClassVar[type[ParameterStack] | None] = None
    #: why several seeds cannot share one stacked update, where ``seed_stack`` is None
    unstacked: ClassVar[str] = "the seed stacks update the SAC family's and DC/AC's losses only"
    #: why the agent cannot act across a live link (None: it can)
    unlinked: ClassVar[str | None] = None
    #: what the latest view delivers with each state beyond it (DC/AC: warm-up and return)
    view_info: ClassVar[tuple[str, ...]] = ()

    name: str = MISSING
    view: str = MISSING
    loss: str = MISSING
    actor_key: str = MISSING
    critic_key: str = MISSING
    freeze_length: int | None = None
    max_delay_quantile: float | None = None
    plugin: str | None = None

    def __post_init__(self) -> None:
        if self.loss != type(self).learner:
            fail("algo.loss", self.loss, f"{type(self).learner!r} in a {type(self).__name__} "
                 "(pick another algo file: algo=<name>)")
        check_choice("algo.view", self.view, VIEWS)
        keys = VIEW_KEYS[self.view]
        for key in ("actor_key", "critic_key"):
            if getattr(self, key) not in keys:
                fail(f"algo.{key}", getattr(self, key),
                     f"{', '.join(keys)} (what view {self.view!r} writes)")
        if self.actor_key == "true_observation":
            fail("algo.actor_key", "true_observation",
                 "a key the agent observes (not the true state)")
        if DCAC_STATE_KEY in (self.actor_key, self.critic_key) and self.learner != "dcac":
            fail(f"algo.{'actor' if self.actor_key == DCAC_STATE_KEY else 'critic'}_key",
                 DCAC_STATE_KEY, "a key other than delayed_state unless algo.loss is dcac")
        if self.view == "freeze":
            check_int("algo.freeze_length", self.freeze_length, 0)
        elif self.freeze_length is not None:
            fail("algo.freeze_length", self.freeze_length, "null unless algo.view is freeze")
        quantile = self.max_delay_quantile
        if quantile is not None:
            if self.view != "conservative":
                fail("algo.max_delay_quantile", quantile, "null unless algo.view is conservative")
            if not 0 < quantile < 1:
                fail("algo.max_delay_quantile", quantile, "a number in (0, 1), or null")
        self.check()

    def check(self) -> None:
        """The agent's own checks (its fields, and the views and keys it allows)."""

    def check_train(self, train: TrainConfig) -> None:
        """Checks against the rest of the train config (the delay process, for one)."""

    def add_transforms(self, env: TransformedEnv, max_delay: int) -> None:
        """Appends what the agent reads beyond the view's entries (after the view)."""

    def replay_buffer(self, train: TrainConfig, device: torch.device) -> TensorDictReplayBuffer:
        """The buffer its updates sample from: uniform transitions."""
        return TensorDictReplayBuffer(storage=LazyTensorStorage(train.buffer_size, device=device),
                                      batch_size=train.batch_size)

    def build(self, train: TrainConfig, env: EnvBase) -> Learner | None:
        """The actor, the acting policy and the losses, on the env's device (None: no
        learner; the run acts at random)."""
        raise NotImplementedError(f"{type(self).__name__}.build")


def features(env: EnvBase, key: str) -> int:
    """The size of the env's observation entry ``key``."""
    return env.observation_spec[key].shape[-1]


def sac_family_kwargs(train: TrainConfig, env: EnvBase) -> dict[str, Any]:
    """The SAC family's shared loss arguments: the temperature's start and form."""
    return {"alpha_init": train.alpha_init, "action_spec": env.full_action_spec[env.action_key],
            "temperature_loss": train.temperature_loss, "fixed_alpha": train.fixed_alpha}


def initialised(loss: LossModule, train: TrainConfig) -> SoftUpdate:
    """The loss's target-network updater, associated before anything reads the target
    parameters (TorchRL warns otherwise), then the initialisation ``train.init`` (which
    copies the online parameters into the targets)."""
    updater = SoftUpdate(loss, tau=train.tau)
    initialise_(loss, train.init)
    return updater


def transforms_of(env: EnvBase) -> list:
    """The transforms of a TransformedEnv, as a list (one transform is not a Compose)."""
    transform = getattr(env, "transform", None)
    if transform is None:
        return []
    return list(transform) if isinstance(transform, Compose) else [transform]
