"""DC/AC, the Delay-Correcting Actor-Critic (Bouteiller et al., ICLR 2021), as a TorchRL loss.

The agent reads x_t = (s_u, a_{t-H}, ..., a_{t-1}, t - u): the latest arrived state, the
whole action buffer and the state's age
([`DelayedStateVector`][torchrl_delay.transforms.delayed_state.DelayedStateVector]), and learns from
the rewards that arrive with its states, r̃
([`ArrivedReward`][torchrl_delay.transforms.arrived_reward.ArrivedReward]). Its critic is a twin
state-value V(x), with targets.

Partial trajectory resampling. A sample is a sub-trajectory of T = H consecutive stored
transitions x_0 -> x_1 -> ... -> x_T of one episode. The current policy picks new actions
along it, ã_i ~ π(· | x̃_i), where x̃_i is x_i with the buffer entries of the actions taken
at x_0..x_{i-1} replaced by ã_0..ã_{i-1}. The observation in x_j (age ω_j) was generated
before the actions taken at x_0..x_{j-1} had any effect iff ω_j >= j, and so were the
rewards that arrived with it; while that holds, the stored sub-trajectory is one the current
policy could have produced. n is the number of leading such steps, cut at the slice's last
stored step and after an episode end.

Terminals. In DC/AC's own environment (``rlrd/wrappers_rd.py``) the done flag travels with
the terminal observation, so it obeys the same ω >= i condition as the rewards: no resampled
action can change whether a used step was terminal. Here the done flag comes on time (the
timing contract every agent shares), so a termination out of x_i is the behaviour's actions'
doing. The paper's argument therefore cuts n *before* a terminal transition beyond the first
(n <= i for a terminal out of x_i, i >= 1): the target bootstraps at x̃_i and never uses a
fall, or the rewards flushed with it, that ã_0..ã_i could have avoided. Only a terminal out
of x_0 ends the target (n = 1, no bootstrap), as the first step is always used. A truncation
(time limit or a segment cut) depends on no action: n may include it, and V bootstraps there.

    y = Σ_{i<n} γ^i (r̃_i - α log π(ã_i | x̃_i)) + γ^n (1 - terminal) min_k V̄_k(x̃_n)

    L_V = Σ_k mean (V_k(x_0) - y)²
    L_π = -mean [ Σ_{i<n} γ^i (-α log π(ã_i | x̃_i)) + γ^n (1 - terminal) min_k V_k(x̃_n) ]

with the gradient of L_π through every ã_i (reparameterised, and through the later x̃_j
that hold it) and not into V's parameters. The first step is always usable when every delay
is at least 1 (ω_1 >= 1), which DC/AC assumes (its environment adds one step of action
delay); a sample with ω_1 = 0 bootstraps at x̃_1 anyway and is counted (``first_step_off_policy``).

``target="rlrd"`` reproduces the recursion of the authors' ``rlrd/dcac.py`` instead, which
differs from their paper's equations in two places (see
[`dcac_targets`][torchrl_delay.objectives.dcac.dcac_targets]); it is there to measure both, not as a
default.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_delay.fast_modules import StackedMLP, TanhGaussian
from torchrl_delay.objectives.sac_family import check_temperature_loss, temperature_terms
from torchrl_delay.transforms.delayed_state import StateLayout

__all__ = ["TARGETS", "DCACLoss", "SliceSteps", "bootstrap_state", "dcac_targets",
           "slice_steps", "usable_steps"]

TARGETS = ("paper", "rlrd")


def usable_steps(next_age: torch.Tensor, real: torch.Tensor, done: torch.Tensor,
                 terminated: torch.Tensor) -> torch.Tensor:
    """n per sample: the leading steps j = 1..T whose x_j satisfies ω_j >= j, stopped at the
    slice's last real step, after the first episode end, and before a terminal transition
    out of x_{j-1} with j >= 2 (see the module's *Terminals*); at least 1.

    ``next_age`` (B, T) is ω of x_1..x_T; ``real`` (B, T) the sampler's mask; ``done`` and
    ``terminated`` (B, T) the end flags of the transitions out of x_0..x_{T-1}.
    """
    steps = torch.arange(1, next_age.shape[-1] + 1, device=next_age.device)
    ended_before = torch.nn.functional.pad((done & real)[..., :-1], (1, 0)).cumsum(-1) > 0
    usable = (next_age >= steps) & real & ~ended_before & ~(terminated & (steps > 1))
    return usable.long().cumprod(-1).sum(-1).clamp(min=1)


def dcac_targets(reward: torch.Tensor, log_prob: torch.Tensor, bootstrap: torch.Tensor,
                 terminal: torch.Tensor, n: torch.Tensor, gamma: float, alpha: torch.Tensor,
                 target: str = "paper", slice_terminal: torch.Tensor | None = None
                 ) -> torch.Tensor:
    """y per sample (B,) from r̃_i, log π(ã_i | x̃_i) (B, T), V(x̃_n) (B,), the terminal flag
    of the transition out of x_{n-1} (B,) and n (B,); leading dimensions before B (a seed
    stack's K) are kept, and α broadcasts against (..., B, T).

    ``target="rlrd"``: the authors' code, which (a) adds γ^n (r̃_n - α log π_n) for every
    sample whose n is below the batch's largest n (its backward recursion does not reset
    the running sum before the bootstrap step), and (b) zeroes V(x̃_n) when the slice's last
    transition is terminal (``slice_terminal``), whether or not n reaches it (its replay puts
    a terminal only there). Pass the actor's terms (reward zero) to get the actor's sum.
    """
    steps = torch.arange(reward.shape[-1], device=reward.device)
    discount = gamma ** steps.to(reward.dtype)
    terms = reward - alpha * log_prob
    used = steps < n.unsqueeze(-1)
    y = (discount * terms * used).sum(-1)
    if target == "rlrd":  # the batch's largest n: over the last batch dimension (per seed)
        extra = (steps == n.unsqueeze(-1)) & (n < n.amax(-1, keepdim=True)).unsqueeze(-1)
        y = y + (discount * terms * extra).sum(-1)
        terminal = slice_terminal if slice_terminal is not None else terminal
    return y + gamma ** n.to(reward.dtype) * (~terminal).to(reward.dtype) * bootstrap


class SliceSteps(NamedTuple):
    """What a batch of slices (..., B, T) says about its steps, each (..., B)."""

    n: torch.Tensor  #: the usable steps (`usable_steps`)
    terminal: torch.Tensor  #: whether the transition out of x_{n-1} is terminal
    slice_terminal: torch.Tensor  #: whether the slice's last real transition is terminal
    needed: torch.Tensor  #: the resampled steps a term reads: n (n + 1 for ``"rlrd"``)


def slice_steps(next_age: torch.Tensor, real: torch.Tensor, done: torch.Tensor,
                terminated: torch.Tensor, target: str) -> SliceSteps:
    """[`SliceSteps`][torchrl_delay.objectives.dcac.SliceSteps] from (..., B, T) ages of x_1..x_T,
    real-step mask and end flags."""
    n = usable_steps(next_age, real, done, terminated)
    length = real.long().cumprod(-1).sum(-1).clamp(min=1)

    def at(step: torch.Tensor) -> torch.Tensor:
        return terminated.gather(-1, (step - 1).unsqueeze(-1)).squeeze(-1)

    needed = n if target == "paper" else (n + 1).clamp(max=next_age.shape[-1])
    return SliceSteps(n, at(n), at(length), needed)


def bootstrap_state(layout: StateLayout, next_state: torch.Tensor, new: torch.Tensor,
                    n: torch.Tensor) -> torch.Tensor:
    """x̃_n (..., D): the next state of transition n - 1 (``next_state`` (..., T, D)) with
    ã_0..ã_{n-1} (``new`` (..., H, A)) in its buffer."""
    index = (n - 1).unsqueeze(-1).unsqueeze(-1).expand(*n.shape, 1, next_state.shape[-1])
    x_n = next_state.gather(-2, index).squeeze(-2)
    return layout.with_last_actions(x_n, new, n)


class DCACLoss(LossModule):
    """DC/AC's value, actor and temperature terms on sub-trajectory batches (B, T).

    Args:
        actor_network: a [`make_actor`][torchrl_delay.models.make_actor] actor on x (``state``).
        value_network: V(x): a TensorDictModule over `ConcatInputs` of an MLP (what
            [`make_value`][torchrl_delay.models.make_value] builds), duplicated ``num_value_nets``
            times with target copies.
        layout: where the action buffer sits in x (the transform's ``layout``).

    Keyword Args:
        num_value_nets: twin critics (2).
        alpha_init: initial temperature; ``fixed_alpha`` keeps it (the authors' code: α =
            entropy_scale / reward_scale = 1 / 5 = 0.2, fixed).
        target_entropy: ``"auto"`` is -dim(A).
        temperature_loss: as the SAC family here (``"log_alpha"`` or ``"alpha"``).
        target: ``"paper"`` (the equations above) or ``"rlrd"`` (the authors' code).
        action_spec: the action spec (for the squashing bounds and -dim(A)).

    Keys ([`set_keys`][torchrl_delay.objectives.bpql.BPQLLoss.set_keys]): ``state`` (x, default
    ``"delayed_state"``), ``age`` (``"state_age"``), ``reward`` (r̃, ``"arrived_reward"``, read
    under ``"next"``), ``done``, ``terminated`` (under ``"next"``), ``mask`` (the sampler's
    real-step flags, ``("collector", "mask")``).

    Examples:
        The latest agent's vector x_t and the arrived rewards r̃, on sub-trajectories of
        T = H = 3 consecutive steps:

        >>> import torch
        >>> from torchrl.envs import Compose, TransformedEnv
        >>> from torchrl_delay import UniformDelay, latest_agent, make_actor
        >>> from torchrl_delay.models import make_value
        >>> from torchrl_delay.objectives import DCACLoss
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> from torchrl_delay.transforms import ArrivedReward, DelayedStateVector
        >>> _ = torch.manual_seed(0)
        >>> vector = DelayedStateVector()
        >>> delayed = latest_agent(UniformDelay(1, 3), info=["warmup", "return"], seed=0)
        >>> env = TransformedEnv(StepIndexEnv(), Compose(delayed, ArrivedReward(), vector))
        >>> env.observation_spec["delayed_state"].shape  # 1 state, 3 actions, 4 ages one-hot
        torch.Size([8])
        >>> layout = vector.layout  # set with the specs
        >>> actor = make_actor("delayed_state", layout.size, env.action_spec, hidden=(32,))
        >>> value = make_value("delayed_state", layout.size, hidden=(32,))
        >>> loss = DCACLoss(actor, value, layout, action_spec=env.action_spec)
        >>> terms = loss(env.rollout(12).reshape(4, 3))  # 4 slices of 3 steps
        >>> sorted(terms.keys())  # doctest: +NORMALIZE_WHITESPACE
        ['alpha', 'entropy', 'first_step_off_policy', 'loss_actor', 'loss_alpha',
         'loss_value', 'steps_used']
        >>> 1 <= float(terms["steps_used"]) <= 3
        True
    """

    @dataclass
    class _AcceptedKeys:
        state: NestedKey = "delayed_state"
        age: NestedKey = "state_age"
        reward: NestedKey = "arrived_reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    actor_network: TensorDictModule
    value_network: TensorDictModule
    actor_network_params: TensorDictParams
    value_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(self, actor_network: TensorDictModule, value_network: TensorDictModule,
                 layout: StateLayout, *, num_value_nets: int = 2, alpha_init: float = 1.0,
                 fixed_alpha: bool = False, target_entropy: str | float = "auto",
                 temperature_loss: str = "alpha", target: str = "paper", action_spec=None,
                 gamma: float = 0.99) -> None:
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"target: got {target!r}; allowed: {', '.join(TARGETS)}")
        self.temperature_loss = check_temperature_loss(temperature_loss)
        self.target, self.layout, self.num_value_nets = target, layout, num_value_nets
        self.fixed_alpha, self.gamma = fixed_alpha, gamma
        self.convert_to_functional(actor_network, "actor_network")
        self.convert_to_functional(value_network, "value_network", expand_dim=num_value_nets,
                                   create_target_params=True)
        self.register_parameter("log_alpha", torch.nn.Parameter(
            torch.tensor(float(alpha_init)).log(), requires_grad=not fixed_alpha))
        if target_entropy == "auto":
            if action_spec is None:
                raise ValueError("action_spec: needed for target_entropy='auto' (-dim(A))")
            target_entropy = -float(action_spec.shape[-1])
        self.register_buffer("target_entropy", torch.tensor(float(target_entropy)))
        self.__dict__["_policy"] = TanhGaussian.from_actor(actor_network, actor_network.in_keys[0]
                                                           if len(actor_network.in_keys) == 1
                                                           else None)
        self.__dict__["_values"] = StackedMLP.from_module(value_network)
        if self._policy is None or self._values is None:
            raise ValueError("actor_network, value_network: DCACLoss takes the modules "
                             "make_actor and make_value build")
        self._set_in_keys()

    # ----------------------------------------------------------------- TorchRL plumbing
    def _set_in_keys(self) -> None:
        keys = self.tensor_keys
        self._in_keys = [keys.state, ("next", keys.state), ("next", keys.age),
                         ("next", keys.reward), ("next", keys.done), ("next", keys.terminated)]

    @property
    def in_keys(self) -> list[NestedKey]:
        return self._in_keys

    @property
    def out_keys(self) -> list[str]:
        return ["loss_value", "loss_actor", "loss_alpha", "alpha", "entropy", "steps_used",
                "first_step_off_policy"]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    def make_value_estimator(self, value_type=None, **hyperparams) -> None:
        """DC/AC's own multi-step target; ``gamma`` is its one hyperparameter."""
        if value_type is not None:
            raise ValueError(f"value_type: DC/AC uses its partial-trajectory target; got "
                             f"{value_type!r} (pass gamma only)")
        self.gamma = float(hyperparams.get("gamma", self.gamma))

    @property
    def _alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    # ----------------------------------------------------------------- the update
    def _resample(self, tensordict: TensorDictBase, needed: torch.Tensor | None = None):
        """ã_i ~ π(· | x̃_i) along the slice: (new actions (B, H, A), log π(ã_i | x̃_i) (B, T)).

        ``needed`` (B,): resample step i of a sample only while i < needed; its later steps
        hold zeros, which no term reads. The chain is sequential (x̃_i holds ã_0..ã_{i-1}),
        and n is small (a mean of about 3 at Δmax 10 on Hopper-v5), so most of a full
        chain's actor passes would go unused (``benchmarks/dcac_chain.py``).
        The noise is drawn for every sample and step all the same, one (B, A) draw a step, so
        that the draws and what follows them do not depend on ``needed``.
        """
        layout, x = self.layout, tensordict.get(self.tensor_keys.state)
        batch, steps = x.shape[0], x.shape[-2]
        actions, log_probs = [], []
        with self.actor_network_params.to_module(self.actor_network):
            for i in range(steps):  # each x̃_i holds ã_0..ã_{i-1}: a sequential chain
                noise = x.new_empty(batch, layout.action_size).normal_()
                rows = None if needed is None or i == 0 else (needed > i).nonzero().squeeze(-1)
                if rows is not None and rows.numel() == batch:
                    rows = None
                if rows is not None and rows.numel() == 0:
                    actions.append(noise.new_zeros(batch, layout.action_size))
                    log_probs.append(noise.new_zeros(batch))
                    continue
                x_i = x[..., i, :] if rows is None else x[rows, i, :]
                if i:
                    earlier = torch.stack(actions, -2)
                    x_i = layout.with_last_actions(
                        x_i, earlier if rows is None else earlier[rows], i)
                action, log_prob = self._policy.sample(
                    x_i, noise if rows is None else noise[rows])
                if rows is not None:
                    action = noise.new_zeros(batch, layout.action_size).index_copy(
                        0, rows, action)
                    log_prob = noise.new_zeros(batch).index_copy(0, rows, log_prob)
                actions.append(action)
                log_probs.append(log_prob)
        new = torch.stack(actions, -2)
        if steps < layout.history_length:
            new = torch.cat([new, new.new_zeros(*new.shape[:-2], layout.history_length - steps,
                                                layout.action_size)], -2)
        return new, torch.stack(log_probs, -1)

    def _bootstrap_state(self, tensordict: TensorDictBase, new: torch.Tensor,
                         n: torch.Tensor) -> torch.Tensor:
        """x̃_n: the next state of transition n - 1 with ã_0..ã_{n-1} in its buffer."""
        return bootstrap_state(self.layout, tensordict.get(("next", self.tensor_keys.state)),
                               new, n)

    def _terms(self, tensordict: TensorDictBase, actor: bool, critic: bool) -> TensorDict:
        keys = self.tensor_keys
        if tensordict.ndim != 2:
            raise ValueError("tensordict: DC/AC takes sub-trajectory batches of shape (B, T) "
                             f"(a SliceSampler's batch_time layout); got {tuple(tensordict.shape)}")
        next_td = tensordict.get("next")
        real = tensordict.get(keys.mask, None)
        real = torch.ones(tensordict.shape, dtype=torch.bool, device=tensordict.device) \
            if real is None else real.reshape(tensordict.shape)
        done = next_td.get(keys.done).reshape(tensordict.shape)
        terminated = next_td.get(keys.terminated).reshape(tensordict.shape)
        next_age = next_td.get(keys.age).reshape(tensordict.shape)
        reward = next_td.get(keys.reward).reshape(tensordict.shape)
        n, terminal, slice_terminal, needed = slice_steps(next_age, real, done, terminated,
                                                          self.target)
        new, log_prob = self._resample(tensordict, needed)
        x_n = self._bootstrap_state(tensordict, new, n)
        alpha = self._alpha
        out = {"alpha": alpha, "entropy": -log_prob[..., 0].detach().mean(),
               "steps_used": n.float().mean(),
               "first_step_off_policy": (next_age[..., 0] < 1).float().mean()}
        if critic:
            with torch.no_grad():
                v_target = self._values(self.target_value_network_params, x_n)
                y = dcac_targets(reward, log_prob.detach(), v_target.min(0).values.squeeze(-1),
                                 terminal, n, self.gamma, alpha, self.target, slice_terminal)
            v = self._values(self.value_network_params, tensordict.get(keys.state)[..., 0, :])
            out["loss_value"] = (v.squeeze(-1) - y).pow(2).mean(-1).sum(0)
        if actor:
            v_new = self._values(self.value_network_params.detach(), x_n)
            objective = dcac_targets(torch.zeros_like(reward), log_prob,
                                     v_new.min(0).values.squeeze(-1), terminal, n, self.gamma,
                                     alpha, self.target, slice_terminal)
            out["loss_actor"] = -objective.mean()
            if self.fixed_alpha:
                out["loss_alpha"] = torch.zeros((), device=log_prob.device)
            else:
                out["loss_alpha"] = temperature_terms(
                    self.log_alpha, log_prob[..., 0] + self.target_entropy,
                    self.temperature_loss).mean()
        return TensorDict(out, batch_size=[])

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Every term on one resampled trajectory (``loss_value``, ``loss_actor``,
        ``loss_alpha``; sum them and step)."""
        return self._terms(tensordict, actor=True, critic=True)

    def critic_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_value`` alone (the first half of a sequential update)."""
        return self._terms(tensordict, actor=False, critic=True)

    def actor_terms(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_actor`` and ``loss_alpha``, on the critic as it is now (a new resampling)."""
        return self._terms(tensordict, actor=True, critic=False)
