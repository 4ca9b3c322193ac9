"""BPQL's loss (Kim et al., NeurIPS 2023), as the paper's Section 3.3 and Appendix B use it.

BPQL is SAC on the constant-delay MDP with one change: the critic is the *beta critic*
Q_β(s, a) on the original state s_t, while the actor π(a | x_t) reads the augmented state
x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}). With twin critics Q_β1, Q_β2 and their targets Q_β',

    y      = r_t + γ (1 - terminated_{t+1}) (min_i Q_β'_i(s_{t+1}, a') - α log π(a' | x_{t+1})),
             a' ~ π(· | x_{t+1})
    L_Q    = Σ_i mean (Q_βi(s_t, a_t) - y)²
    L_π    = mean α log π(ã | x_t) - min_i Q_βi(s_t, ã),   ã ~ π(· | x_t) (reparameterised)
    L_α    = -mean log α (log π(ã | x_t) + H̄),   H̄ = -dim(A)

TorchRL's `SACLoss` (version 2, no value network) computes
exactly these terms once its Q network reads the true state and its actor the augmented
state, because it routes every input through the modules' ``in_keys``: so this class
reuses it and adds what BPQL means on top. It names the two views in its accepted keys
(``augmented_state`` and ``state``) and refuses modules that mix them. A critic that read
x_t would be conservative-SAC, an actor that read s_t would cheat, since s_t is not
observable at time t. It also takes the paper's defaults (Table 4): squared error,
α initialised to 0.2 and tuned towards H̄ = -dim(A).

The loss's own defaults are the paper's (α starts at Table 4's 0.2; TorchRL's log-α
temperature loss). The train recipe's protocol (``configs/train.yaml``) departs from them
for every SAC-family agent alike, towards BPQL's code, because its choices measured
faster (the learner-choice ablation, ``BENCHMARKS.md``): α starting at 1 with the loss
-α (log π + H̄) (``alpha_init``, ``temperature_loss``;
[`sac_family`][torchrl_delay.objectives.sac_family]), orthogonal weights and zero biases
([`initialise_`][torchrl_delay.objectives.initialise_]), and the update order it chose
(`critic_terms` / `actor_terms` for a critic-first step). Truncation is not termination: only
``terminated`` cuts the bootstrap.
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import SACLoss

from torchrl_delay.objectives.sac_family import SACFamilyMixin, check_temperature_loss

__all__ = ["BPQLLoss"]


def _keys_read(module: TensorDictModule) -> set[NestedKey]:
    return {key if isinstance(key, str) or len(key) > 1 else key[0] for key in module.in_keys}


class BPQLLoss(SACFamilyMixin, SACLoss):
    """The BPQL loss: actor on x_t (``augmented_state``), twin beta critic on s_t (``state``).

    Args:
        actor_network: a stochastic TorchRL actor (e.g. ``ProbabilisticActor`` with a
            ``TanhNormal``) reading the augmented state.
        qvalue_network: Q_β(s, a), reading the original state and the action, writing
            ``state_action_value``; duplicated ``num_qvalue_nets`` times as in SAC.

    Keyword Args:
        num_qvalue_nets: number of beta critics (default 2, the twin of the paper).
        loss_function: critic regression loss (default ``"l2"``, as BPQL).
        alpha_init: initial temperature (default 0.2, the paper's Table 4).
        target_entropy: ``"auto"`` is -dim(A).
        temperature_loss: ``"log_alpha"`` (TorchRL's -log α (log π + H̄), the default) or
            ``"alpha"`` (BPQL's code's -α (log π + H̄));
            see [`torchrl_delay.objectives.sac_family`][torchrl_delay.objectives.sac_family].
        augmented_state_key, state_key: the two views' keys, when they are not the
            defaults (the same as calling
            [`set_keys`][torchrl_delay.objectives.bpql.BPQLLoss.set_keys] right after construction,
            which would be too late for the check of the modules' keys).
        **kwargs: the remaining keyword arguments of `SACLoss`.

    Re-map keys with [`set_keys`][torchrl_delay.objectives.bpql.BPQLLoss.set_keys], as for any
    TorchRL loss; on top of SAC's keys (``action``, ``reward``, ``done``, ``terminated``,
    ``state_action_value``, ``log_prob``, ``priority``) it accepts ``augmented_state`` (what the
    actor must read, default ``"augmented_state"``) and ``state`` (what the critic must read,
    default ``"true_observation"``, the key [`DelayedObservation`][torchrl_delay.DelayedObservation]
    writes).

    Returns, from ``forward``, a TensorDict with ``loss_actor``, ``loss_qvalue``,
    ``loss_alpha``, ``alpha`` and ``entropy``; sum the three losses and step one optimiser
    per parameter group (or one for all). Its forward is SACLoss's own: the reference the
    seed stack ([`SeedStack`][torchrl_delay.objectives.seed_stack.SeedStack], the train loop's
    update, for one seed or several) is held equal to.

    Examples:
        The actor reads x_t, the twin beta critic s_t (``true_observation``):

        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import BPQLLoss, UniformDelay, conservative_agent
        >>> from torchrl_delay import make_actor, make_qvalue
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> _ = torch.manual_seed(0)
        >>> env = TransformedEnv(StepIndexEnv(), conservative_agent(UniformDelay(1, 3)))
        >>> actor = make_actor("augmented_state", 1 + 3, env.action_spec, hidden=(32, 32))
        >>> qvalue = make_qvalue(["true_observation"], 1 + 1, hidden=(32, 32))
        >>> loss = BPQLLoss(actor, qvalue)
        >>> terms = loss(env.rollout(8))
        >>> sorted(terms.keys())
        ['alpha', 'entropy', 'loss_actor', 'loss_alpha', 'loss_qvalue']
        >>> (terms["loss_actor"] + terms["loss_qvalue"] + terms["loss_alpha"]).backward()

        A critic on the augmented state is refused (that would be conservative-SAC):

        >>> BPQLLoss(actor, make_qvalue(["augmented_state"], 4 + 1, hidden=(32,)))
        Traceback (most recent call last):
        ...
        ValueError: qvalue_network: reads the augmented state 'augmented_state'; ...
    """

    @dataclass
    class _AcceptedKeys(SACLoss._AcceptedKeys):
        """SAC's keys plus the two views of BPQL.

        Attributes:
            augmented_state: the key of x_t (and of x_{t+1} under ``"next"``), read by the
                actor only. Defaults to ``"augmented_state"``.
            state: the key of the original state s_t (and s_{t+1} under ``"next"``), read
                by the beta critic only. Defaults to ``"true_observation"``.
        """

        augmented_state: NestedKey = "augmented_state"
        state: NestedKey = "true_observation"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        *,
        num_qvalue_nets: int = 2,
        loss_function: str = "l2",
        alpha_init: float = 0.2,
        target_entropy: str | float = "auto",
        augmented_state_key: NestedKey | None = None,
        state_key: NestedKey | None = None,
        temperature_loss: str = "log_alpha",
        **kwargs,
    ) -> None:
        self.temperature_loss = check_temperature_loss(temperature_loss)
        if "value_network" in kwargs and kwargs["value_network"] is not None:
            raise ValueError(
                "value_network: BPQL has no state-value network (SAC version 2); got one."
            )
        self._views_checked = False
        super().__init__(
            actor_network,
            qvalue_network,
            num_qvalue_nets=num_qvalue_nets,
            loss_function=loss_function,
            alpha_init=alpha_init,
            target_entropy=target_entropy,
            **kwargs,
        )
        self._views_checked = True
        self.set_keys(augmented_state=augmented_state_key, state=state_key)

    def set_keys(self, **kwargs) -> None:
        """As `LossModule.set_keys`; a re-mapping the modules do not fit is undone."""
        previous = {name: getattr(self.tensor_keys, name) for name in kwargs
                    if name in self._AcceptedKeys.__dataclass_fields__}
        try:
            super().set_keys(**kwargs)
        except ValueError:
            for name, value in previous.items():
                setattr(self.tensor_keys, name, value)
            raise

    def _set_in_keys(self) -> None:
        """SAC's in_keys plus s_{t+1}: the beta critic's target reads ``("next", state)``."""
        super()._set_in_keys()
        action = self.tensor_keys.action
        next_state = [("next", key) for key in self.qvalue_network.in_keys if key != action]
        self._in_keys = list(dict.fromkeys([*self._in_keys, *next_state]))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        if getattr(self, "_views_checked", False):
            self._check_views()

    def _check_views(self) -> None:
        """Refuses modules that read the wrong view (x_t for the critic, s_t for the actor)."""
        x_key, s_key = self.tensor_keys.augmented_state, self.tensor_keys.state
        actor_reads = _keys_read(self.actor_network)
        critic_reads = _keys_read(self.qvalue_network)
        if x_key not in actor_reads:
            raise ValueError(
                f"actor_network: BPQL's actor reads the augmented state {x_key!r}, but its "
                f"in_keys are {sorted(map(str, actor_reads))}; pass an actor on {x_key!r} or "
                f"set_keys(augmented_state=...)."
            )
        if s_key in actor_reads:
            raise ValueError(
                f"actor_network: reads the original state {s_key!r}, which the agent cannot "
                "observe at time t; BPQL's actor reads only the augmented state."
            )
        if x_key in critic_reads:
            raise ValueError(
                f"qvalue_network: reads the augmented state {x_key!r}; that is "
                "conservative-SAC, not BPQL (use torchrl.objectives.SACLoss for it)."
            )
        if s_key not in critic_reads:
            raise ValueError(
                f"qvalue_network: BPQL's beta critic reads the original state {s_key!r}, but "
                f"its in_keys are {sorted(map(str, critic_reads))}; pass a critic on "
                f"{s_key!r} or set_keys(state=...)."
            )
