"""Builds what a train config names: the delayed env, the policy, its losses."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import (
    CatFrames,
    CatTensors,
    Compose,
    DoubleToFloat,
    DTypeCastTransform,
    EnvBase,
    GymEnv,
    TransformedEnv,
)
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_delay._torchrl import UniformStartSliceSampler
from torchrl_delay.agents import (
    conservative_agent,
    constant_delay_agent,
    latest_agent,
    normal_agent,
)
from torchrl_delay.belief import BeliefTransformer, DelayedBeliefPolicy
from torchrl_delay.model_based import DynamicsModel, PredictiveActor
from torchrl_delay.models import FastTanhActor, make_actor, make_qvalue, make_value
from torchrl_delay.objectives import BPQLLoss, DCACLoss, DynamicsLoss, SACFamilyLoss, initialise_
from torchrl_delay.objectives.vdpo import VDPOBeliefLoss
from torchrl_delay.training.config import AlgoConfig, delay_process, max_delay_of
from torchrl_delay.transforms import ArrivedReward, DelayedObservation, DelayedStateVector

__all__ = [
    "AGED_STATE_KEY",
    "Learner",
    "append_policy_inputs",
    "delay_process",
    "delay_transform",
    "make_env",
    "make_learner",
    "make_replay_buffer",
    "seed_env",
    "transforms_of",
]

#: x_t with its age t - u appended, for policies on a variable-length view.
AGED_STATE_KEY = "augmented_state_with_age"
#: s_{t-Δ+1}, ..., s_t concatenated (VDPO's reconstruction and KL targets)
TRUE_WINDOW_KEY = "true_state_window"


def make_env(
    cfg: Mapping, algo: AlgoConfig, seed: int, render_mode: str | None = None,
    device: torch.device | str = "cpu",
) -> TransformedEnv:
    """The gymnasium task, in float32, with the agent's view of the delays on top.

    The simulator steps on the CPU; its outputs are put on ``device``, where the delay
    transforms keep their queues and the policy acts.
    """
    kwargs = {"render_mode": render_mode} if render_mode else {}
    base = GymEnv(
        cfg["env"]["id"], max_episode_steps=cfg["env"].get("max_episode_steps"),
        device=device, **kwargs
    )
    env = TransformedEnv(base, DoubleToFloat())
    transform = delay_transform(cfg["delay"], algo, check_arrivals=cfg.get("check_arrivals", False))
    if transform is not None:
        env.append_transform(transform)
    if algo.loss == "vdpo":  # the true states s_{t-Δ+1..t}: the belief's targets (learner-side)
        (delayed,) = [t for t in transforms_of(env) if isinstance(t, DelayedObservation)]
        env.append_transform(CatFrames(delayed.max_delay, dim=-1, in_keys=["true_observation"],
                                       out_keys=[TRUE_WINDOW_KEY]))
    if algo.loss == "dcac":  # the rewards that arrive with the states, and x_t as one vector
        env.append_transform(ArrivedReward())
        env.append_transform(DelayedStateVector(out_key=algo.actor_key))
    append_policy_inputs(env, algo)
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


def delay_transform(delay: Mapping, algo: AlgoConfig,
                    check_arrivals: bool = False) -> DelayedObservation | None:
    """The agent's view of the delays: the transform its ``algo.view`` names.

    ``check_arrivals``: the conservative view simulates every arrival and checks each due
    state's (:class:`DelayedObservation`'s ``check_arrivals=True``; it does anyway where a
    state can be late)."""
    if algo.view == "none":
        return None
    if algo.view == "constant":
        return constant_delay_agent(max_delay_of(delay))
    process = delay_process(delay)
    if algo.view == "normal":
        return normal_agent(process)
    if algo.view == "latest":  # DC/AC also reads the return delivered with each state
        return latest_agent(process, **({"info": ("warmup", "return")}
                                        if algo.loss == "dcac" else {}))
    if algo.view == "freeze":
        return DelayedObservation(process, "freeze", max_delay=algo.freeze_length)
    if algo.max_delay_quantile is not None:  # Appendix A.2's pseudo-maximum
        return conservative_agent(process, max_delay=process.quantile(algo.max_delay_quantile),
                                  late="reuse")
    return conservative_agent(process, check_arrivals=True if check_arrivals else None)


def make_replay_buffer(cfg: Mapping, algo: AlgoConfig, device: torch.device
                       ) -> TensorDictReplayBuffer:
    """Uniform transitions; for DC/AC, sub-trajectories of Δmax steps.

    DC/AC's batches are (batch_size, Δmax): slices of one episode, starting at a uniformly
    drawn stored transition and cut short (``("collector", "mask")``) where the episode, or
    what has been stored of it, ends first."""
    storage = LazyTensorStorage(cfg["buffer_size"], device=device)
    if algo.loss != "dcac":
        return TensorDictReplayBuffer(storage=storage, batch_size=cfg["batch_size"])
    length = max(max_delay_of(cfg["delay"]), 1)
    sampler = UniformStartSliceSampler(slice_len=length, end_key=("next", "done"),
                                       strict_length=False, span=(False, True),
                                       output_layout="batch_time")
    return TensorDictReplayBuffer(storage=storage, sampler=sampler,
                                  batch_size=cfg["batch_size"] * length)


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


@dataclass
class Learner:
    """What learns and what acts.

    Attributes:
        actor: the trained actor (a :func:`~torchrl_delay.models.make_actor` actor).
        policy: what acts in the env; it shares the actor's parameters (and the model's).
        loss: the agent's loss, SACLoss or BPQLLoss.
        model_loss: delayed-SAC's :class:`~torchrl_delay.objectives.DynamicsLoss`, VDPO's
            :class:`~torchrl_delay.objectives.vdpo.VDPOBeliefLoss` (its delayed policy), or
            None.
        updater: the loss's target-network updater (TorchRL's ``SoftUpdate``).
    """

    actor: ProbabilisticActor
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
        """Actor, critics, temperature (and model): one Adam parameter group each."""
        critic = getattr(self.loss, "qvalue_network_params", None)
        if critic is None:  # DC/AC's state-value critics
            critic = self.loss.value_network_params
        groups = [
            {"params": list(self.loss.actor_network_params.values(True, True))},
            {"params": list(critic.values(True, True))},
            {"params": [self.loss.log_alpha]},
        ]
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
        """Every how many updates :meth:`periodic_losses` runs a burst of as many steps (VDPO's
        KL schedule); 0: no burst."""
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


def make_learner(cfg: Mapping, algo: AlgoConfig, env: EnvBase) -> Learner:
    """The actor, the acting policy and the losses of the algorithm, on the env's device."""
    hidden = list(cfg["hidden"])
    action_spec = env.full_action_spec[env.action_key]
    action_size = action_spec.shape[-1]
    device = env.device
    # Delayed-SAC's actor lives on the original state; the others read what the policy reads.
    actor_key = algo.critic_key if algo.loss == "delayed_sac" else algo.actor_key
    actor = make_actor(actor_key, _features(env, actor_key), action_spec, hidden).to(device)
    with torch.no_grad():  # materialise the modules' shapes on a real input
        actor(env.fake_tensordict())
    kwargs = {"alpha_init": cfg["alpha_init"], "action_spec": action_spec,
              "temperature_loss": cfg["temperature_loss"],
              "fixed_alpha": cfg.get("fixed_alpha", False)}
    if algo.loss == "dcac":
        (layout,) = [t.layout for t in transforms_of(env) if isinstance(t, DelayedStateVector)]
        value = make_value(algo.critic_key, _features(env, algo.critic_key), hidden).to(device)
        loss = DCACLoss(actor, value, layout, target=algo.dcac_target, gamma=cfg["gamma"],
                        **kwargs).to(device)
        updater = _initialised(loss, cfg)
        return Learner(actor, FastTanhActor(actor), loss, updater=updater)
    if algo.loss == "vdpo":
        return _vdpo_learner(cfg, algo, env, kwargs)
    critic = make_qvalue([algo.critic_key], _features(env, algo.critic_key) + action_size,
                         hidden).to(device)
    if algo.loss == "bpql":
        loss = BPQLLoss(actor, critic, augmented_state_key=algo.actor_key,
                        state_key=algo.critic_key, **kwargs)
    else:
        loss = SACFamilyLoss(actor, critic, num_qvalue_nets=2, loss_function="l2",
                                  **kwargs)
    loss.to(device)
    updater = _initialised(loss, cfg)  # after the loss: it stacks (and resamples) the critics
    loss.make_value_estimator(gamma=cfg["gamma"])
    if algo.loss != "delayed_sac":
        return Learner(actor, FastTanhActor(actor), loss, updater=updater)
    state_size = _features(env, algo.critic_key)
    model = DynamicsModel(state_size, action_size, hidden).to(device)
    model_loss = DynamicsLoss(model).to(device)
    model_loss.set_keys(state=algo.critic_key)
    history = (_features(env, "augmented_state") - state_size) // action_size
    policy = PredictiveActor(actor, model, state_size, history,
                             age_key=None if algo.view == "conservative" else "state_age")
    return Learner(actor, policy, loss, model_loss, updater)


def _initialised(loss: LossModule, cfg: Mapping) -> SoftUpdate:
    """The loss's target-network updater, associated before anything reads the target
    parameters (TorchRL warns otherwise), then the initialisation ``cfg["init"]`` (which
    copies the online parameters into the targets)."""
    updater = SoftUpdate(loss, tau=cfg["tau"])
    initialise_(loss, cfg["init"])
    return updater


def _vdpo_learner(cfg: Mapping, algo: AlgoConfig, env: EnvBase, kwargs: dict) -> Learner:
    """VDPO: the reference SAC on the true state, the delayed policy and its belief loss."""
    hidden, device = list(cfg["hidden"]), env.device
    action_spec = env.full_action_spec[env.action_key]
    state_size, action_size = _features(env, algo.critic_key), action_spec.shape[-1]
    reference = make_actor(algo.critic_key, state_size, action_spec, hidden).to(device)
    critic = make_qvalue([algo.critic_key], state_size + action_size, hidden).to(device)
    with torch.no_grad():
        reference(env.fake_tensordict())
    loss = SACFamilyLoss(reference, critic, num_qvalue_nets=2, loss_function="l2",
                         **kwargs).to(device)
    updater = _initialised(loss, cfg)
    loss.make_value_estimator(gamma=cfg["gamma"])
    (delayed,) = [t for t in transforms_of(env) if isinstance(t, DelayedObservation)]
    belief = BeliefTransformer(state_size, action_size, delayed.max_delay,
                               width=algo.belief_width, heads=algo.belief_heads,
                               layers=algo.belief_layers, dropout=algo.belief_dropout).to(device)
    belief_loss = VDPOBeliefLoss(belief, reference, kl_every=algo.kl_every).to(device)
    policy = DelayedBeliefPolicy(belief, action_spec.space.low.to(device),
                                 action_spec.space.high.to(device))
    return Learner(reference, policy, loss, belief_loss, updater)
