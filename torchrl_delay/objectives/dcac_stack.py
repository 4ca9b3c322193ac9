"""K seeds' DC/AC losses trained as one: [`DCACLoss`][torchrl_delay.objectives.dcac.DCACLoss]'s
terms with a leading seed dimension.

[`DCACSeedStack`][torchrl_delay.objectives.dcac_stack.DCACSeedStack] holds K
[`DCACLoss`][torchrl_delay.objectives.DCACLoss] es' parameters stacked
([`ParameterStack`][torchrl_delay.objectives.seed_stack.ParameterStack]: the actor's (K, ...), the
twin V's and their targets' (K, 2, ...), log α (K,)) and computes every seed's terms at once, each
seed on its own (B, T) batch of slices and its own noise:

    y^k   = Σ_{i<n} γ^i (r̃_i - α^k log π^k(ã_i | x̃_i)) + γ^n (1 - terminal) min_j V̄_j^k(x̃_n)
    L_V^k = Σ_j mean_b (V_j^k(x_0) - y^k)²
    L_π^k = -mean_b [ Σ_{i<n} γ^i (-α^k log π^k(ã_i | x̃_i)) + γ^n (1 - terminal) min_j V_j^k(x̃_n) ]

([`torchrl_delay.objectives.dcac`][torchrl_delay.objectives.dcac] has the symbols and the ``"rlrd"``
variant, whose "largest n of the batch" is each seed's own), and steps on Σ_k of them.

The resampling chain ã_i ~ π(· | x̃_i) is sequential along the slice, and a sample's step i
is computed only while a term reads it (i < n, as `DCACLoss._resample`). Across
seeds, step i runs on as many rows as the seed that needs the most: each seed's needed rows
are gathered to the front, the padding rows are computed and dropped. Each seed's noise is
one (B, A) draw a step for the whole chain, as its own loss draws it, so seed k of a stack
draws what its single-seed loss draws; only the batched products' summation order differs
(``tests/test_dcac_stack.py``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict.utils import NestedKey

from torchrl_delay.objectives.dcac import DCACLoss, bootstrap_state, dcac_targets, slice_steps
from torchrl_delay.objectives.sac_family import temperature_terms
from torchrl_delay.objectives.seed_stack import ParameterStack

__all__ = ["DCACSeedStack"]


class DCACSeedStack(ParameterStack):
    """K seeds' [`DCACLoss`][torchrl_delay.objectives.dcac.DCACLoss] es, trained as one (see the
    module docstring); the arguments are
    [`ParameterStack`][torchrl_delay.objectives.seed_stack.ParameterStack]'s. With ``sequential``,
    the value step comes first and the actor's terms take a new resampling on the updated V
    ([`DCACLoss.critic_terms`][torchrl_delay.objectives.dcac.DCACLoss.critic_terms], then
    [`DCACLoss.actor_terms`][torchrl_delay.objectives.dcac.DCACLoss.actor_terms]); else one
    resampling feeds one step on every term
    ([`DCACLoss.forward`][torchrl_delay.objectives.dcac.DCACLoss.forward])."""

    critic_network = "value_network"
    #: a single-seed run updates through DCACLoss: at one seed the stack's update took 1.15x
    #: the loss's time (Hopper-v5, Δmax 5 and 10, ``benchmarks/dcac_seeds.py``); at 5 seeds
    #: a seed's share of it took 0.82x and 0.90x
    single_seed = False
    metrics = ("loss_value", "loss_actor", "loss_alpha", "alpha", "entropy", "steps_used",
               "first_step_off_policy")

    def __init__(self, losses: Sequence[DCACLoss], lr: float, tau: float,
                 sequential: bool) -> None:
        super().__init__(losses, lr, tau, sequential)
        first = losses[0]
        self.keys = first.tensor_keys
        self.layout, self.target, self.gamma = first.layout, first.target, first.gamma
        self.fixed_alpha = first.fixed_alpha
        self.target_entropy = float(first.target_entropy)

    @staticmethod
    def refusal(loss) -> str | None:
        if not isinstance(loss, DCACLoss):
            return f"it is a {type(loss).__name__}, not a DCACLoss"
        return None

    @staticmethod
    def _choices(loss: DCACLoss) -> tuple:
        return (loss.temperature_loss, loss.target, loss.fixed_alpha, float(loss.gamma),
                loss.layout, float(loss.target_entropy), loss.num_value_nets,
                tuple(loss.in_keys))

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.keys
        return [keys.state, keys.mask, ("next", keys.state), ("next", keys.age),
                ("next", keys.reward), ("next", keys.done), ("next", keys.terminated)]

    def draw_noise(self, batch_size: int, action_size: int,
                   device: torch.device | None = None) -> torch.Tensor:
        """(R, T, B, A), T = H: one (B, A) draw a chain step, for each of the update's R
        resamplings (2 when ``sequential``, else 1), in that order."""
        shape = (batch_size, action_size)
        return torch.stack([
            torch.stack([torch.empty(shape, device=device).normal_()
                         for _ in range(self.layout.history_length)])
            for _ in range(2 if self.sequential else 1)])

    # --- the update ------------------------------------------------------------------
    def _resample(self, x: torch.Tensor, noise: torch.Tensor, needed: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
        """ã_i ~ π^k(· | x̃_i) along each slice: (new actions (K, B, H, A), log π (K, B, T)).
        ``x`` (K, B, T, D); ``noise`` (K, T, B, A); step i of a sample runs while
        i < ``needed`` (K, B), and holds zeros after."""
        seeds, batch, steps = x.shape[:3]
        layout, size = self.layout, self.layout.action_size
        actions: list[torch.Tensor] = []
        log_probs: list[torch.Tensor] = []
        for i in range(steps):  # each x̃_i holds ã_0..ã_{i-1}: a sequential chain
            use = needed > i  # (K, B)
            counts = use.sum(-1)
            width = int(counts.max())
            if width == 0:  # no term reads this step or any later one
                actions.extend([x.new_zeros(seeds, batch, size)] * (steps - i))
                log_probs.extend([x.new_zeros(seeds, batch)] * (steps - i))
                break
            x_i, eps = x[:, :, i], noise[:, i]
            earlier = torch.stack(actions, -2) if i else None
            if width == batch:
                rows = None
            else:  # each seed's needed rows first (in order), padded to the widest seed
                rows = torch.argsort((~use).to(torch.int8), dim=-1, stable=True)[:, :width]
                x_i = x_i.gather(1, rows.unsqueeze(-1).expand(-1, -1, x_i.shape[-1]))
                eps = eps.gather(1, rows.unsqueeze(-1).expand(-1, -1, size))
                if earlier is not None:
                    earlier = earlier.gather(1, rows[..., None, None].expand(-1, -1, i, size))
            if earlier is not None:
                x_i = layout.with_last_actions(x_i, earlier, i)
            action, log_prob = self.actor.sample(self.actor_params, x_i, eps)
            if rows is None:
                if not bool(use.all()):  # another seed needs every row: zero the rest
                    action = torch.where(use.unsqueeze(-1), action, 0.0)
                    log_prob = torch.where(use, log_prob, 0.0)
            else:  # back to each row's place; the padding goes to a slot that is dropped
                slot = torch.where(torch.arange(width, device=x.device) < counts.unsqueeze(-1),
                                   rows, batch)
                action = x.new_zeros(seeds, batch + 1, size).scatter(
                    1, slot.unsqueeze(-1).expand(-1, -1, size), action)[:, :batch]
                log_prob = x.new_zeros(seeds, batch + 1).scatter(1, slot, log_prob)[:, :batch]
            actions.append(action)
            log_probs.append(log_prob)
        new = torch.stack(actions, -2)
        if steps < layout.history_length:
            new = torch.cat([new, new.new_zeros(seeds, batch, layout.history_length - steps,
                                                size)], -2)
        return new, torch.stack(log_probs, -1)

    def terms(self, batch: Mapping[NestedKey, torch.Tensor], noise: torch.Tensor,
              actor: bool, critic: bool) -> dict[str, torch.Tensor]:
        """Every seed's terms on one resampling (``noise`` (K, T, B, A)), each (K,):
        ``loss_value`` where ``critic``, ``loss_actor`` and ``loss_alpha`` where ``actor``,
        and α, the entropy estimate, the mean n and the share of off-policy first steps."""
        keys = self.keys
        x = batch[keys.state]  # (K, B, T, D)
        shape = x.shape[:3]
        if shape[-1] != self.layout.history_length:
            raise ValueError(f"batch: slices of H = {self.layout.history_length} steps "
                             f"expected, got {shape[-1]}")
        next_age, reward, done, terminated = (
            batch[("next", key)].reshape(shape)
            for key in (keys.age, keys.reward, keys.done, keys.terminated))
        n, terminal, slice_terminal, needed = slice_steps(
            next_age, batch[keys.mask].reshape(shape), done, terminated, self.target)
        with torch.set_grad_enabled(actor and torch.is_grad_enabled()):
            new, log_prob = self._resample(x, noise, needed)
        x_n = bootstrap_state(self.layout, batch[("next", keys.state)], new, n)
        alpha = self.log_alpha.detach().exp()
        per_step_alpha = alpha.view(-1, 1, 1)
        out = {"alpha": alpha, "entropy": -log_prob[..., 0].detach().mean(-1),
               "steps_used": n.float().mean(-1),
               "first_step_off_policy": (next_age[..., 0] < 1).float().mean(-1)}
        if critic:
            with torch.no_grad():
                bootstrap = self.critic.grouped(self.target_params, x_n)  # (K, 2, B, 1)
                y = dcac_targets(reward, log_prob.detach(),
                                 bootstrap.min(1).values.squeeze(-1), terminal, n,
                                 self.gamma, per_step_alpha, self.target, slice_terminal)
            v = self.critic.grouped(self.critic_params, x[:, :, 0]).squeeze(-1)  # (K, 2, B)
            out["loss_value"] = (v - y.unsqueeze(1)).pow(2).mean(-1).sum(1)
        if actor:
            value = self.critic.grouped(self.critic_params.detach(), x_n)
            objective = dcac_targets(torch.zeros_like(reward), log_prob,
                                     value.min(1).values.squeeze(-1), terminal, n, self.gamma,
                                     per_step_alpha, self.target, slice_terminal)
            out["loss_actor"] = -objective.mean(-1)
            if self.fixed_alpha:
                out["loss_alpha"] = torch.zeros_like(alpha)
            else:
                out["loss_alpha"] = temperature_terms(
                    self.log_alpha.unsqueeze(-1), log_prob[..., 0] + self.target_entropy,
                    self.temperature_loss).mean(-1)
        return out

    def update(self, batch: Mapping[NestedKey, torch.Tensor],
               noise: torch.Tensor) -> dict[str, torch.Tensor]:
        """One update of every seed: ``batch`` holds (K, B, T, ...) tensors by key
        ([`in_keys`][torchrl_delay.objectives.seed_stack.ParameterStack.in_keys]), ``noise`` (R, K,
        T, B, A) the seeds'
        [`draw_noise`][torchrl_delay.objectives.dcac_stack.DCACSeedStack.draw_noise]. Returns the
        per-seed `metrics`, each (K,) (the actor's resampling's, where there are two, as a
        single-seed sequential update logs them)."""
        if self.sequential:
            critic = self.terms(batch, noise[0], actor=False, critic=True)
            self._step(critic["loss_value"].sum())
            actor = self.terms(batch, noise[1], actor=True, critic=False)
            self._step((actor["loss_actor"] + actor["loss_alpha"]).sum())
            terms = {**critic, **actor}
        else:
            terms = self.terms(batch, noise[0], actor=True, critic=True)
            self._step((terms["loss_value"] + terms["loss_actor"] + terms["loss_alpha"]).sum())
        self._soft_update()
        return {key: value.detach() for key, value in terms.items()}
