"""An agent as one config class: what it reads, how it is checked, and what it builds.

Every agent of the train recipe is a dataclass that subclasses
[`AlgoConfig`][torchrl_delay.learners.base.AlgoConfig] (the schema of its ``configs/algo`` files)
and is registered under its ``learner`` name
([`register_learner`][torchrl_delay.learners.registry.register_learner]). The base class holds what
all agents share: the view of the delays (``view``, one of
[`VIEWS`][torchrl_delay.views.VIEWS], with its ``freeze_length`` and ``max_delay_quantile``) and
the keys the actor and the critic read, checked against what the view writes and what the agent
declares it accepts. A subclass adds its own fields and checks, and
[`AlgoConfig.build`][torchrl_delay.learners.base.AlgoConfig.build] returns its
[`Learner`][torchrl_delay.learners.base.Learner] from a
[`BuildContext`][torchrl_delay.learners.context.BuildContext]. The recipe, the loop, the seeds code
and the evaluation only call these methods and read these declarations; none of them dispatches on
an agent's or a view's name.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import torch
from omegaconf import MISSING
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_delay.checks import ConfigError, check_choice, check_int, fail
from torchrl_delay.delays import DelayProcess
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.objectives.initialisation import initialise_
from torchrl_delay.objectives.seed_stack import ParameterStack
from torchrl_delay.views import VIEWS

__all__ = ["UPDATE_ORDERS", "AlgoConfig", "Learner", "initialised", "sac_family_kwargs"]

#: the update orders: one summed step (``joint``), or the critic's step then the actor's
#: (``sequential``, which needs a loss with ``critic_terms`` and ``actor_terms``)
UPDATE_ORDERS = ("joint", "sequential")
#: the loss attributes that name its networks' parameters, in the optimiser's group order
_NAMED_GROUPS = ("actor_network_params", "qvalue_network_params", "value_network_params")


@dataclass
class Learner:
    """What learns and what acts: the default learner of any TorchRL ``LossModule``.

    One update is ``loss(batch)``: the sum of every ``loss_*`` entry it returns, one Adam
    step over the loss's parameters, then ``updater.step()`` (``update_order: joint``); or,
    where the loss has ``critic_terms(batch)`` and ``actor_terms(batch)``, a step on the
    first and then a step on the second, on the critic just updated (``sequential``). Every
    scalar the loss returns is logged.

    Attributes:
        actor: the trained actor.
        policy: what acts in the env; it shares the actor's parameters (None: the actor).
        loss: the agent's main loss, any TorchRL ``LossModule``.
        model_loss: a second loss stepped beside the critic (delayed-SAC's dynamics model,
            VDPO's delayed policy), or None.
        updater: the target-network updater (TorchRL's ``SoftUpdate``), stepped after each
            update; None where the loss has no target networks.
    """

    actor: TensorDictModuleBase
    policy: TensorDictModuleBase | None
    loss: LossModule
    model_loss: LossModule | None = None
    updater: SoftUpdate | None = None

    def __post_init__(self) -> None:
        if self.policy is None:
            self.policy = self.actor

    @classmethod
    def of_loss(cls, loss: LossModule, context: BuildContext, actor: TensorDictModuleBase,
                policy: TensorDictModuleBase | None = None,
                model_loss: LossModule | None = None) -> Learner:
        """The learner of a built loss, with the run's choices applied: its target updater
        (``SoftUpdate`` at ``context.tau``, where the loss has target networks) and the
        initialisation ``context.init``
        ([`initialised`][torchrl_delay.learners.base.initialised])."""
        updater = initialised(loss, context) if _has_targets(loss) else None
        if updater is None:
            initialise_(loss, context.init)
        return cls(actor, policy, loss, model_loss, updater)

    @property
    def _losses(self) -> dict[str, LossModule]:
        """The losses by checkpoint name."""
        named = {"loss": self.loss}
        if self.model_loss is not None:
            named["model"] = self.model_loss
        return named

    @property
    def update_orders(self) -> tuple[str, ...]:
        """The update orders its losses support: ``joint`` always, ``sequential`` where the
        loss splits its terms."""
        split = all(callable(getattr(self.loss, name, None))
                    for name in ("critic_terms", "actor_terms"))
        return ("joint", "sequential") if split else ("joint",)

    def parameter_groups(self) -> list[dict]:
        """One Adam parameter group each for the actor, the critics (Q or V), the temperature
        (where the loss has them: ``actor_network_params``, ``qvalue_network_params``,
        ``value_network_params``, ``log_alpha``) and the model, then one for every other
        trained parameter of the losses: nothing a loss trains is left out."""
        groups, seen = [], set()

        def add(params) -> None:
            fresh = [p for p in params if id(p) not in seen]
            seen.update(id(p) for p in fresh)
            if fresh:
                groups.append({"params": fresh})

        for name in _NAMED_GROUPS:
            params = getattr(self.loss, name, None)
            if params is not None:
                add(params.values(True, True))
        if isinstance(getattr(self.loss, "log_alpha", None), torch.Tensor):
            add([self.loss.log_alpha])
        if self.model_loss is not None:
            add(self.model_loss.parameters())
        add(p for p in self.loss.parameters() if p.requires_grad)
        return groups

    @property
    def in_keys(self) -> list[NestedKey]:
        """Every entry a loss reads (what the replay buffer must keep)."""
        keys = [k for loss in self._losses.values() for k in loss.in_keys]
        return list(dict.fromkeys(keys))

    def stored_keys(self, env: EnvBase) -> list[NestedKey]:
        """The entries the replay keeps: what the losses read (`in_keys`) that ``env``
        produces. A key a loss declares but computes itself (TorchRL's ``REDQLoss`` lists the
        sampled action's log-probability) is not stored; one it truly needs fails the first
        update, naming it."""
        produced = {unravel_key(key) for key in env.fake_tensordict().keys(True, True)}
        return [key for key in self.in_keys if unravel_key(key) in produced]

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
        """Every term of one joint step (the losses' ``forward``)."""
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
        """Loads every loss's state, strictly; a buffer its loss creates on first use (TorchRL's
        ``REDQLoss`` and ``CQLLoss`` keep ``target_entropy_buffer`` so) is created first."""
        if "loss" not in state:  # a checkpoint from before the learner held several losses
            state = {"loss": state}
        for name, loss in self._losses.items():
            _create_lazy_buffers(loss, state[name])
            loss.load_state_dict(state[name])

    def check_round_trip(self, env: EnvBase, learner: str, forward: bool = True) -> None:
        """Refuses, at build time, a learner whose losses fail on a batch of the env's
        entries or whose checkpoint would not load back: its ``state_dict`` loaded into a copy
        of itself, before any update and after one forward pass on the env's fake data (which
        creates what a loss creates on first use). The forward runs on a copy, with the RNG
        state restored, so the learner is as built. ``forward=False``: no forward pass (a
        loss that reads batches of another shape than transitions, DC/AC's slices)."""
        states = [self.state_dict()]
        if forward:
            with torch.random.fork_rng(devices=[]):
                used = copy.deepcopy(self)
                # what the replay keeps of the env's entries: what a sampled batch holds
                fake = env.fake_tensordict().select(*self.stored_keys(env)).expand(2).clone()
                try:
                    used.losses(fake)
                except Exception as error:  # the loss's own error, named in one line
                    raise ConfigError(
                        f"algo.learner: {learner!r}'s {type(self.loss).__name__} fails on a "
                        f"batch of what the replay keeps ({type(error).__name__}: "
                        f"{_first_line(error)}); allowed: a loss whose in_keys name every entry "
                        "it reads (the replay keeps those); TorchRL's stock actor-critic losses "
                        "give their critic the entries their actor reads, so for them "
                        "algo.critic_key is algo.actor_key") from None
            states.append(used.state_dict())
        for state in states:
            fresh = copy.deepcopy(self)
            try:
                fresh.load_state_dict(state)
            except (RuntimeError, KeyError) as error:
                raise ConfigError(
                    f"algo.learner: {learner!r}'s {type(self.loss).__name__} does not load its "
                    f"own state_dict, so a resume would fail ({_first_line(error)}); "
                    "allowed: losses whose state_dict round-trips") from None


def _first_line(error: BaseException) -> str:
    """The first line of an error's text, without TensorDict's wrapping."""
    cause = error
    while cause.__cause__ is not None and not str(cause).strip():
        cause = cause.__cause__
    lines = [line.strip() for line in str(cause).strip().splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


def _has_targets(loss: LossModule) -> bool:
    """Whether the loss holds target networks (``target_*_params``, TorchRL's convention)."""
    return any(name.startswith("target_") and name.endswith("_params")
               for name, _ in loss.named_children()) or any(
        name.startswith("target_") and name.endswith("_params") for name in vars(loss))


def _create_lazy_buffers(module: torch.nn.Module, state: Mapping[str, torch.Tensor]) -> None:
    """Registers each top-level buffer of ``state`` that ``module`` holds as None (or lacks),
    with the saved value's shape: the buffers TorchRL's losses create on first use."""
    own = module.state_dict(keep_vars=True)
    for key, value in state.items():
        if key in own or "." in key or not isinstance(value, torch.Tensor):
            continue
        if getattr(module, key, None) is None:
            if hasattr(module, key):
                delattr(module, key)
            module.register_buffer(key, torch.empty_like(value))


@dataclass
class AlgoConfig:
    """What an agent is made of (the schema of ``configs/algo/*.yaml``): the fields every
    agent has. A subclass per agent sets ``learner``'s default to its registered name, adds
    its own fields and implements [`build`][torchrl_delay.learners.base.AlgoConfig.build].

    Attributes:
        name: the agent's name (run folders are named after it).
        view: how delayed states are used, one of [`VIEWS`][torchrl_delay.views.VIEWS]:
            ``"none"`` (no delay at all), ``"normal"`` (Definition 1), ``"latest"``,
            ``"freeze"`` (Appendix A.1), ``"conservative"`` (s_{t-Δmax} under the random
            delays) or ``"constant"`` (the constant-delay MDP, Δ = Δmax).
        learner: the registered name of the agent's class (what builds its learner).
        actor_key: what the policy reads. ``"augmented_state_with_age"`` is x_t with the
            age t - u appended (the variable-length views).
        critic_key: what the critic reads (with the action).
        freeze_length: the freeze view's maximum augmented-state length, in actions.
        max_delay_quantile: the conservative view's pseudo-maximum (Appendix A.2): Δ is
            this quantile of the delay process, and a late state reuses the last one.
        plugin: where an agent defined outside the library is registered: a module to
            import (``package.module``) or a Python file (a path relative to the config file
            that names it). None for the library's own agents.
    """

    #: the seed stack that trains the agent's seeds as one update
    #: ([`ParameterStack`][torchrl_delay.objectives.seed_stack.ParameterStack]'s subclass for its
    #: loss); None: one seed per process, through the learner's own losses
    seed_stack: ClassVar[type[ParameterStack] | None] = None
    #: why several seeds cannot share one stacked update, where ``seed_stack`` is None
    unstacked: ClassVar[str] = "it declares no seed stack (AlgoConfig.seed_stack)"
    #: why the agent cannot act across a live link (None: it can)
    unlinked: ClassVar[str | None] = None
    #: what the latest view delivers with each state beyond it (DC/AC: warm-up and return)
    view_info: ClassVar[tuple[str, ...]] = ()
    #: the views it accepts (None: every view)
    views: ClassVar[tuple[str, ...] | None] = None
    #: the keys its actor and its critic may read (None: any the view writes)
    actor_keys: ClassVar[tuple[str, ...] | None] = None
    critic_keys: ClassVar[tuple[str, ...] | None] = None
    #: the keys its own transforms write (``add_transforms``), which its keys may name too
    added_keys: ClassVar[tuple[str, ...]] = ()
    #: the update orders it supports; the first is its default (``update_order: null``)
    update_orders: ClassVar[tuple[str, ...]] = ("joint",)
    #: whether it learns (False: the random agent; no update is expected of it)
    learns: ClassVar[bool] = True

    name: str = MISSING
    view: str = MISSING
    learner: str = MISSING
    actor_key: str = MISSING
    critic_key: str = MISSING
    freeze_length: int | None = None
    max_delay_quantile: float | None = None
    plugin: str | None = None

    def __post_init__(self) -> None:
        registered = registered_name(type(self))
        if self.learner != registered:
            fail("algo.learner", self.learner, f"{registered!r} in a {type(self).__name__} "
                 "(pick another algo file: algo=<name>)")
        check_choice("algo.view", self.view, tuple(VIEWS))
        if self.views is not None and self.view not in self.views:
            fail("algo.view", self.view, f"{', '.join(self.views)} (what {registered} reads)")
        view = VIEWS[self.view]
        for key, accepted in (("actor_key", self.actor_keys), ("critic_key", self.critic_keys)):
            written = (*view.keys, *self.added_keys)
            allowed = [k for k in written if accepted is None or k in accepted]
            if getattr(self, key) not in allowed:
                fail(f"algo.{key}", getattr(self, key),
                     f"{', '.join(allowed)} (what view {self.view!r} writes and "
                     f"{registered} reads)")
        if self.actor_key == "true_observation":
            fail("algo.actor_key", "true_observation",
                 "a key the agent observes (not the true state)")
        for option in ("freeze_length", "max_delay_quantile"):
            users = [v.name for v in VIEWS.values() if option in v.options]
            if option in view.required:
                check_int(f"algo.{option}", getattr(self, option), 0)
            elif getattr(self, option) is not None and option not in view.options:
                fail(f"algo.{option}", getattr(self, option),
                     f"null unless algo.view is {' or '.join(users)}")
        quantile = self.max_delay_quantile
        if quantile is not None and not 0 < quantile < 1:
            fail("algo.max_delay_quantile", quantile, "a number in (0, 1), or null")
        self.check()

    @property
    def delayed(self) -> bool:
        """Whether its view delays anything (every view but ``none``)."""
        return VIEWS[self.view].delayed

    def check(self) -> None:
        """The agent's own checks (its fields)."""

    def check_delay(self, delay: DelayProcess | None) -> None:
        """Checks against the run's delay process (None: no delay)."""

    def add_transforms(self, env: TransformedEnv, max_delay: int) -> None:
        """Appends what the agent reads beyond the view's entries (after the view)."""

    def replay_buffer(self, context: BuildContext) -> TensorDictReplayBuffer:
        """The buffer its updates sample from: uniform transitions."""
        return TensorDictReplayBuffer(
            storage=LazyTensorStorage(context.buffer_size, device=context.device),
            batch_size=context.batch_size)

    def build(self, context: BuildContext) -> Learner | None:
        """The actor, the acting policy and the losses, on the env's device (None: no
        learner; the run acts at random)."""
        raise NotImplementedError(f"{type(self).__name__}.build")


def registered_name(schema: type[AlgoConfig]) -> str:
    """The name a config class is registered under: its ``learner`` field's default."""
    field = schema.__dataclass_fields__.get("learner")
    name = None if field is None else field.default
    return "" if name is MISSING or not isinstance(name, str) else name


def sac_family_kwargs(context: BuildContext) -> dict:
    """The SAC family's shared loss arguments: the temperature's start and form."""
    return {"alpha_init": context.alpha_init, "action_spec": context.action_spec,
            "temperature_loss": context.temperature_loss, "fixed_alpha": context.fixed_alpha}


def initialised(loss: LossModule, context: BuildContext) -> SoftUpdate:
    """The loss's target-network updater, associated before anything reads the target
    parameters (TorchRL warns otherwise), then the initialisation ``context.init`` (which
    copies the online parameters into the targets)."""
    updater = SoftUpdate(loss, tau=context.tau)
    initialise_(loss, context.init)
    return updater
