"""K seeds' SAC-family losses trained as one: parameters stacked on a leading seed dimension.

[`SeedStack`][torchrl_delay.objectives.seed_stack.SeedStack] takes K built losses of one
configuration ([`BPQLLoss`][torchrl_delay.objectives.bpql.BPQLLoss] or
[`SACFamilyLoss`][torchrl_delay.objectives.sac_family.SACFamilyLoss], one per seed, each with its
own initialisation) and holds copies of their parameters stacked on a leading dimension of size K:
the actor's (K, ...), the twin critics' and their targets' (K, 2, ...), log α (K,). One update
computes every seed's terms at once, each seed on its own batch and its own noise:

    L_Q^k  = mean_b Σ_i (Q_i^k(s_b, a_b) - y_b^k)²,
             y_b^k = r_b + γ (1 - d_b) (min_i Q̄_i^k(s'_b, a'_b) - α^k log π^k(a'_b | x'_b))
    L_π^k  = mean_b α^k log π^k(ã_b | x_b) - min_i Q_i^k(s_b, ã_b)
    L_α^k  = -mean_b log α^k (log π^k(ã_b | x_b) + H̄)    (or α^k (...), ``temperature_loss``)

(x is what the actor reads and s what the critic reads: the augmented and the original
state for BPQL, one key for SAC), and steps on Σ_k of them. Because no seed's term reads
another seed's parameters, each seed's gradient is its own loss's; Adam and the soft
update act element by element, so stacked they equal K separate ones. What differs from K
separate [`BPQLLoss`][torchrl_delay.objectives.BPQLLoss] updates is only the summation order
inside the batched matrix products (``tests/test_seed_stack.py``).

Every linear layer of every seed and twin is one ``baddbmm``
(`grouped`): the per-op cost of a small
update (about 15 µs an op on this CPU, most of a 64x64 update) is paid once for K seeds.

[`ParameterStack`][torchrl_delay.objectives.seed_stack.ParameterStack] holds what every seed stack
shares (DC/AC's is [`DCACSeedStack`][torchrl_delay.objectives.dcac_stack.DCACSeedStack]): the
stacked parameters, one Adam, the soft update.
[`load`][torchrl_delay.objectives.seed_stack.ParameterStack.load] copies the K losses' parameters
and Adam states in; [`store`][torchrl_delay.objectives.seed_stack.ParameterStack.store] copies them
back, so each seed's checkpoint keeps the single-seed format;
[`sync_actors`][torchrl_delay.objectives.seed_stack.ParameterStack.sync_actors] refreshes the
per-seed actors that act in the envs. The train loop draws each seed's noise with
[`draw_noise`][torchrl_delay.objectives.seed_stack.ParameterStack.draw_noise], in the order its own
loss draws it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule, SACLoss
from torchrl.objectives.value import TD0Estimator

from torchrl_delay.fast_modules import StackedMLP, TanhGaussian
from torchrl_delay.objectives.optim import fused_adam
from torchrl_delay.objectives.sac_family import temperature_terms

__all__ = ["ParameterStack", "SeedStack", "seed_stack_refusal"]

#: the per-seed metrics an update returns, each of shape (K,)
METRICS = ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy")


def seed_stack_refusal(loss: SACLoss) -> str | None:
    """Why ``loss`` cannot be stacked (None when it can)."""
    critics = StackedMLP.from_module(loss.qvalue_network)
    actor_key = loss.actor_network.module[0].in_keys[0] if hasattr(
        loss.actor_network, "module") else None
    policy = None if actor_key is None else TanhGaussian.from_actor(loss.actor_network,
                                                                     actor_key)
    checks = [
        (critics is not None and len(loss.qvalue_network.in_keys) == 2
         and loss.qvalue_network.in_keys[1] == loss.tensor_keys.action,
         "the critic is not an MLP over (state, action) (make_qvalue's)"),
        (policy is not None, "the actor is not a tanh-Gaussian MLP (make_actor's)"),
        (isinstance(loss.value_estimator, TD0Estimator), "the value estimator is not TD(0)"),
        (loss.loss_function == "l2", f"loss_function is {loss.loss_function!r}, not 'l2'"),
        (loss.reduction == "mean", f"reduction is {loss.reduction!r}, not 'mean'"),
        (loss.num_qvalue_nets == 2, "it does not have twin critics"),
        (loss.min_log_alpha is None and loss.max_log_alpha is None, "α is clamped"),
        (loss.target_entropy is not None, "it has no target entropy"),
    ]
    for ok, why in checks:
        if not ok:
            return why
    return None


class _StackedActor:
    """The seed-stacked actor: the MLP as grouped matrix products, then loc/scale and tanh."""

    def __init__(self, loss: SACLoss) -> None:
        self.in_key: NestedKey = loss.actor_network.module[0].in_keys[0]
        self.head = TanhGaussian.from_actor(loss.actor_network, self.in_key)
        mlp, self.loc_scale = self.head.params_module[0], self.head.params_module[-1]
        names = {id(p): key for key, p in loss.actor_network_params.items(True, True)}
        first = next(m for m in mlp.modules() if isinstance(m, torch.nn.Linear))
        prefix = names[id(first.weight)][:-2]
        self.mlp = StackedMLP.from_sequential(mlp, prefix)
        if self.mlp is None:
            raise ValueError("actor: the actor's network is not a Sequential of Linear layers")

    def sample(self, params: TensorDictBase, inputs: torch.Tensor, noise: torch.Tensor):
        loc, scale = self.loc_scale(self.mlp.grouped(params, inputs).squeeze(1))
        return self.head.squash(loc, scale, noise)


class ParameterStack:
    """K seeds' losses of one configuration, their parameters stacked on a leading seed
    dimension: the actor's (K, ...), the critics' and their targets' (K, N, ...), log α (K,),
    with one Adam over them (the per-seed Adam's three groups) and the soft update.

    A subclass sets the loss attribute of its critics (`critic_network`), says which
    losses it takes ([`refusal`][torchrl_delay.objectives.seed_stack.ParameterStack.refusal]), what
    a batch must hold ([`in_keys`][torchrl_delay.objectives.seed_stack.ParameterStack.in_keys]), how
    a seed draws its noise
    ([`draw_noise`][torchrl_delay.objectives.seed_stack.ParameterStack.draw_noise]) and the update
    itself ([`update`][torchrl_delay.objectives.seed_stack.ParameterStack.update]).

    Args:
        losses: K losses of one configuration (same class, keys, sizes and choices).
        lr: Adam's learning rate (one Adam over the actor, critic and α groups, as the
            train loop's per-seed one).
        tau: the soft update's rate (TorchRL's ``SoftUpdate(tau=...)``).
        sequential: the update order: the critic steps first, then the actor and α terms
            on the updated critic (``True``), or one step on the summed terms.
    """

    #: the loss attribute of the critics (its ``_params`` and ``target_..._params`` hold
    #: their parameters and their targets')
    critic_network: str = "qvalue_network"
    #: the per-seed metrics [`update`][torchrl_delay.objectives.seed_stack.ParameterStack.update]
    #: returns, each of shape (K,)
    metrics: tuple[str, ...] = ()
    #: whether a single-seed run takes its updates from the stack (K = 1) rather than from
    #: its loss: where the stack at one seed is at least as fast as the loss
    single_seed: bool = True

    def __init__(self, losses: Sequence[LossModule], lr: float, tau: float,
                 sequential: bool) -> None:
        if not losses:
            raise ValueError("losses: at least one loss expected, got none")
        first = losses[0]
        for k, loss in enumerate(losses):
            why = self.refusal(loss)
            if why is not None:
                raise ValueError(f"losses[{k}]: cannot be stacked: {why}")
            if type(loss) is not type(first) or self._choices(loss) != self._choices(first):
                raise ValueError(f"losses[{k}]: another class or choices than losses[0] "
                                 f"({self._choices(loss)} against {self._choices(first)}); "
                                 "the stacked seeds must share one configuration")
        self.seeds = len(losses)
        self.sequential = sequential
        self.temperature_loss = first.temperature_loss
        self.actor = _StackedActor(first)
        self.critic = StackedMLP.from_module(getattr(first, self.critic_network))
        # the soft update's weight, computed as TorchRL's SoftUpdate computes it
        self.soft_weight = 1 - (1 - tau)

        def stacked(name: str) -> TensorDict:
            return torch.stack([getattr(loss, name).data.clone() for loss in losses]
                               ).contiguous()

        self.actor_params = stacked("actor_network_params")
        self.critic_params = stacked(f"{self.critic_network}_params")
        self.target_params = stacked(f"target_{self.critic_network}_params")
        self.log_alpha = torch.stack([loss.log_alpha.detach().clone() for loss in losses])
        for leaf in self._trained():
            leaf.requires_grad_(True)
        self.log_alpha.requires_grad_(first.log_alpha.requires_grad)  # False: α is fixed
        self.optimizer = fused_adam(self._groups(), lr=lr)  # as the train loop's per seed

    # --- what a subclass says ----------------------------------------------------------
    @staticmethod
    def refusal(loss: LossModule) -> str | None:
        """Why ``loss`` cannot be stacked (None when it can)."""
        raise NotImplementedError

    @staticmethod
    def _choices(loss: LossModule) -> tuple:
        """The loss's choices that the stacked seeds must share."""
        return (loss.temperature_loss, bool(getattr(loss, "fixed_alpha", False)))

    @property
    def in_keys(self) -> list[NestedKey]:
        """The batch entries [`update`][torchrl_delay.objectives.seed_stack.ParameterStack.update]
        reads, each stacked to (K, *batch, ...)."""
        raise NotImplementedError

    def draw_noise(self, batch_size: int, action_size: int,
                   device: torch.device | None = None) -> torch.Tensor:
        """One seed's standard-normal draws for one update, in the order its own loss draws
        them (call it inside the seed's RNG stream)."""
        raise NotImplementedError

    def update(self, batch: Mapping[NestedKey, torch.Tensor],
               noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """One update of every seed: ``batch`` holds (K, ...) tensors by key
        ([`in_keys`][torchrl_delay.objectives.seed_stack.ParameterStack.in_keys]), ``noise`` the
        seeds' [`draw_noise`][torchrl_delay.objectives.seed_stack.ParameterStack.draw_noise] stacked
        on dimension 1. Returns the per-seed `metrics`, each (K,)."""
        raise NotImplementedError

    # --- parameters ------------------------------------------------------------------
    def _groups(self) -> list[dict]:
        """The per-seed Adam's groups, stacked: actor, critics, temperature."""
        return [{"params": list(self.actor_params.values(True, True))},
                {"params": list(self.critic_params.values(True, True))},
                {"params": [self.log_alpha]}]

    def _trained(self) -> list[torch.Tensor]:
        return [p for group in self._groups() for p in group["params"]]

    @torch.no_grad()
    def load(self, losses: Sequence[LossModule],
             optimizers: Sequence[torch.optim.Optimizer]) -> None:
        """Copies K losses' parameters and their Adams' states into the stack."""
        self._check(losses, optimizers)
        pairs = [(self.actor_params, "actor_network_params"),
                 (self.critic_params, f"{self.critic_network}_params"),
                 (self.target_params, f"target_{self.critic_network}_params")]
        for stacked, name in pairs:
            for k, loss in enumerate(losses):
                stacked[k].update_(getattr(loss, name).data)
        for k, loss in enumerate(losses):
            self.log_alpha[k].copy_(loss.log_alpha.detach())
        states = [opt.state_dict()["state"] for opt in optimizers]
        self.optimizer.state.clear()
        for index, param in enumerate(self._trained()):
            per_seed = [state.get(index) for state in states]
            if all(s is None for s in per_seed):
                continue
            if any(s is None for s in per_seed) or len({float(s["step"]) for s in per_seed}) > 1:
                raise ValueError("optimizers: the seeds' Adam states are at different steps; "
                                 "stacked seeds update in lockstep")
            self.optimizer.state[param] = {
                "step": per_seed[0]["step"].clone(),
                **{name: torch.stack([s[name] for s in per_seed]).to(param.device)
                   for name in ("exp_avg", "exp_avg_sq")},
            }

    @torch.no_grad()
    def store(self, losses: Sequence[LossModule],
              optimizers: Sequence[torch.optim.Optimizer]) -> None:
        """Copies the stack back into the K losses and their Adams (the reverse of
        [`load`][torchrl_delay.objectives.seed_stack.ParameterStack.load]), e.g. before each seed
        writes its checkpoint."""
        self._check(losses, optimizers)
        self.sync_actors(losses)
        for k, loss in enumerate(losses):
            getattr(loss, f"{self.critic_network}_params").data.update_(self.critic_params[k])
            getattr(loss, f"target_{self.critic_network}_params").data.update_(
                self.target_params[k])
            loss.log_alpha.data.copy_(self.log_alpha[k])
        stacked_state = self.optimizer.state
        for k, opt in enumerate(optimizers):
            params = [p for group in opt.param_groups for p in group["params"]]
            for mine, theirs in zip(self._trained(), params, strict=True):
                state = stacked_state.get(mine)
                if state:
                    opt.state[theirs] = {"step": state["step"].clone(),
                                         "exp_avg": state["exp_avg"][k].clone(),
                                         "exp_avg_sq": state["exp_avg_sq"][k].clone()}

    @torch.no_grad()
    def sync_actors(self, losses: Sequence[LossModule]) -> None:
        """The stacked actor parameters into the K losses' actors (what acts in the envs)."""
        for k, loss in enumerate(losses):
            loss.actor_network_params.data.update_(self.actor_params[k])

    def _check(self, losses, optimizers) -> None:
        if len(losses) != self.seeds or len(optimizers) != self.seeds:
            raise ValueError(f"losses, optimizers: {self.seeds} of each expected (one per "
                             f"seed), got {len(losses)} and {len(optimizers)}")

    def _step(self, total: torch.Tensor) -> None:
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()

    @torch.no_grad()
    def _soft_update(self) -> None:
        self.target_params.lerp_(self.critic_params, self.soft_weight)


class SeedStack(ParameterStack):
    """The SAC family's losses of K seeds ([`BPQLLoss`][torchrl_delay.objectives.bpql.BPQLLoss] or
    [`SACFamilyLoss`][torchrl_delay.objectives.sac_family.SACFamilyLoss]), trained as one (see the
    module docstring); the arguments are
    [`ParameterStack`][torchrl_delay.objectives.seed_stack.ParameterStack]'s.
    """

    metrics = METRICS

    def __init__(self, losses: Sequence[SACLoss], lr: float, tau: float,
                 sequential: bool) -> None:
        super().__init__(losses, lr, tau, sequential)
        first = losses[0]
        self.critic_key: NestedKey = first.qvalue_network.in_keys[0]
        keys = first.tensor_keys
        self.action_key, self.reward_key = keys.action, keys.reward
        self.terminated_key = keys.terminated
        self.gamma = float(first.value_estimator.gamma)
        self.target_entropy = float(first.target_entropy)

    refusal = staticmethod(seed_stack_refusal)

    @property
    def in_keys(self) -> list[NestedKey]:
        return list(dict.fromkeys([
            self.actor.in_key, self.critic_key, self.action_key,
            ("next", self.actor.in_key), ("next", self.critic_key),
            ("next", self.reward_key), ("next", self.terminated_key)]))

    def draw_noise(self, batch_size: int, action_size: int,
                   device: torch.device | None = None) -> torch.Tensor:
        """(2, B, A): the draws for a' (the target), then ã (the actor)."""
        shape = (batch_size, action_size)
        return torch.stack([torch.empty(shape, device=device).normal_(),
                            torch.empty(shape, device=device).normal_()])

    # --- the update ------------------------------------------------------------------
    def critic_terms(self, batch: Mapping[NestedKey, torch.Tensor],
                     noise: torch.Tensor) -> torch.Tensor:
        """L_Q per seed, shape (K,); ``noise`` (K, B, A) draws a' ~ π(· | x')."""
        alpha = self.log_alpha.detach().exp().unsqueeze(-1)  # (K, 1)
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(
                self.actor_params, batch[("next", self.actor.in_key)], noise)
            next_q = self.critic.grouped(self.target_params, batch[("next", self.critic_key)],
                                         next_action).squeeze(-1)  # (K, 2, B)
            next_value = (next_q - (alpha * next_log_prob).unsqueeze(1)).min(1).values
            not_terminated = (~batch[("next", self.terminated_key)]).squeeze(-1)
            target = (batch[("next", self.reward_key)].squeeze(-1)
                      + self.gamma * not_terminated.to(next_value.dtype) * next_value)
        q = self.critic.grouped(self.critic_params, batch[self.critic_key],
                                batch[self.action_key]).squeeze(-1)  # (K, 2, B)
        return (q - target.unsqueeze(1)).pow(2).sum(1).mean(-1)

    def actor_terms(self, batch: Mapping[NestedKey, torch.Tensor],
                    noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """L_π and L_α per seed (and α, the entropy estimate), each (K,), on the critics as
        they are now; ``noise`` (K, B, A) draws ã ~ π(· | x)."""
        action, log_prob = self.actor.sample(self.actor_params, batch[self.actor.in_key], noise)
        new_q = self.critic.grouped(self.critic_params.detach(), batch[self.critic_key],
                                    action).squeeze(-1).min(1).values  # (K, B)
        alpha = self.log_alpha.detach().exp()
        loss_actor = (alpha.unsqueeze(-1) * log_prob - new_q).mean(-1)
        loss_alpha = temperature_terms(self.log_alpha.unsqueeze(-1),
                                       log_prob + self.target_entropy,
                                       self.temperature_loss).mean(-1)
        return {"loss_actor": loss_actor, "loss_alpha": loss_alpha, "alpha": alpha,
                "entropy": -log_prob.detach().mean(-1)}

    def update(self, batch: Mapping[NestedKey, torch.Tensor],
               noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """One update of every seed: ``batch`` holds (K, B, ...) tensors by key, ``noise``
        (2, K, B, A) the draws for a' (the target) and ã (the actor), in that order (the
        order each seed's own loss draws them). Returns the per-seed terms, each (K,)."""
        loss_qvalue = self.critic_terms(batch, noise[0])
        if self.sequential:
            self._step(loss_qvalue.sum())
            terms = self.actor_terms(batch, noise[1])
            self._step((terms["loss_actor"] + terms["loss_alpha"]).sum())
        else:
            terms = self.actor_terms(batch, noise[1])
            self._step((loss_qvalue + terms["loss_actor"] + terms["loss_alpha"]).sum())
        self._soft_update()
        return {"loss_qvalue": loss_qvalue.detach(),
                **{key: value.detach() for key, value in terms.items()}}
