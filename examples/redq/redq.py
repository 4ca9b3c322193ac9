"""Conservative REDQ on TorchRL's own ``REDQLoss``: one file of configuration and
construction, no subclass of the loss.

REDQ (Chen et al., ICLR 2021) keeps N critics and takes the minimum over a random subset of
M of them in its target. Here the actor π(· | x_t) and the N critics Q_i(x_t, a) read the
augmented state x_t = (s_{t-Δ}, a_{t-Δ}, ..., a_{t-1}) of the constant-delay MDP: under the
conservative agent the random delays become the constant delay Δ = Δmax, so a delay-free
loss runs on x_t unchanged. (``REDQLoss`` gives its critics the entries its actor reads, so a
beta critic on the original state, as BPQL's, needs a loss of its own: see
``examples/td3_bpql``.) The library's default learner wraps the loss: its ``forward``, the sum
of its ``loss_*`` terms, one Adam step, TorchRL's ``SoftUpdate``.

A config names this file in ``algo.plugin`` (``configs/algo/conservative_redq.yaml`` beside
it, relative to that file)::

    python recipes/train.py -cd examples/redq/configs algo=conservative_redq \\
        delay=uniform env=inverted_pendulum
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from torchrl.objectives import REDQLoss

from torchrl_delay.plugin import (
    AlgoConfig,
    BuildContext,
    FastTanhActor,
    Learner,
    check_int,
    fail,
    make_qvalue,
    register_learner,
    tanh_gaussian_actor,
)


@register_learner
@dataclass
class REDQConfig(AlgoConfig):
    """REDQ: a tanh-Gaussian actor and ``num_qvalue_nets`` critics on x_t (``actor_key`` =
    ``critic_key``), the target's minimum over ``sub_sample_len`` of them.

    Attributes:
        num_qvalue_nets: N, the critics (REDQ's 10; 5 here, for a CPU).
        sub_sample_len: M, the critics the target's minimum is taken over (REDQ's 2).
    """

    actor_keys: ClassVar[tuple[str, ...]] = ("augmented_state",)  # x_t
    critic_keys: ClassVar[tuple[str, ...]] = ("augmented_state",)  # REDQLoss: the actor's

    learner: str = "redq"
    num_qvalue_nets: int = 5
    sub_sample_len: int = 2

    def check(self) -> None:
        check_int("algo.num_qvalue_nets", self.num_qvalue_nets, 1)
        if not 1 <= self.sub_sample_len <= self.num_qvalue_nets:
            fail("algo.sub_sample_len", self.sub_sample_len,
                 f"an integer in [1, algo.num_qvalue_nets] ([1, {self.num_qvalue_nets}])")

    def build(self, context: BuildContext) -> Learner:
        actor = tanh_gaussian_actor(context, self.actor_key)
        critic = make_qvalue([self.critic_key],
                             context.features(self.critic_key) + context.action_spec.shape[-1],
                             list(context.hidden)).to(context.device)
        loss = REDQLoss(actor, critic, num_qvalue_nets=self.num_qvalue_nets,
                        sub_sample_len=self.sub_sample_len, loss_function="l2",
                        alpha_init=context.alpha_init, fixed_alpha=context.fixed_alpha,
                        action_spec=context.action_spec).to(context.device)
        loss.make_value_estimator(gamma=context.gamma)
        return Learner.of_loss(loss, context, actor, FastTanhActor(actor))
