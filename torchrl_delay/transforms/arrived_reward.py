"""The reward stream a delayed agent receives: the rewards that arrive with its states.

Under observation delays the rewards travel with the states (the timing contract,
``docs/transforms.md``), so what has reached the agent by step t is
R(u_t) = r_0 + ... + r_{u_t - 1}, the return up to its used state s_{u_t}
([`DelayedObservation`][torchrl_delay.transforms.observation_delay.DelayedObservation]'s
``delay_return`` entry). The rewards that arrive during step t are the increment

    r̃_t = R(u_{t+1}) - R(u_t),

zero when no newer state arrived, several rewards at once when the used state jumps. At a
terminal step everything not delivered yet arrives with the done signal: r̃_t = R(t + 1) -
R(u_t), so that an episode's arrived rewards sum to its return (DC/AC's environment keeps
stepping until the terminal state arrives; here the rest comes at once, undiscounted). At a
truncation the rest is never delivered, as there: the learner bootstraps instead.

DC/AC learns from r̃ rather than from r_t = r(s_t, a_t): r̃_t depends only on actions taken
before s_{u_{t+1}} was generated, which is what lets it resample the later actions of a
sub-trajectory (Bouteiller et al., 2021, Section 4). The terminal step's flush is the
exception: it holds rewards of later actions too, and the termination itself comes on time
(in DC/AC's environment it travels with the terminal state).
[`DCACLoss`][torchrl_delay.objectives.DCACLoss] therefore stops its resampled target before a
terminal step beyond the sample's first, so neither the flush nor the fall enters a target the
resampled actions could have changed.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["ArrivedReward"]


class ArrivedReward(Transform):
    """Writes r̃_t, the rewards that arrived during step t, under ``out_key`` (next).

    Place it after a [`DelayedObservation`][torchrl_delay.DelayedObservation] that emits ``return``
    among its ``info`` entries. It keeps the true return so far under ``true_return_key`` and a
    copy of the delivered one under ``delivered_key`` in the tensordict itself (as TorchRL's
    ``RewardSum`` keeps ``episode_reward``; the delay transform's own entries are dropped
    from the step's input), so it holds no state of its own: resets, clones and checkpoints
    need nothing from it. Policies must not read the true return: it is declared in
    [`privileged_keys`][torchrl_delay.transforms.arrived_reward.ArrivedReward.privileged_keys],
    which [`check_policy_keys`][torchrl_delay.check_policy_keys] refuses.

    Args:
        return_key: the delivered return R(u_t) (``DelayedObservation(info=["return"])``).
        out_key: where r̃_t goes.
        true_return_key: the running true return R(t).
        delivered_key: R(u_t) as of the last step, read back at the next one.
        terminated_key: the terminal flag (a truncation delivers nothing more).

    Examples:
        ``StepIndexEnv``'s rewards are r_t = t. Under a constant delay of 2 they arrive
        late, and at the terminal step the rest arrives at once, so the arrived rewards
        sum to the episode's return:

        >>> from torchrl.envs import Compose, TransformedEnv
        >>> from torchrl_delay import ConstantDelay, DelayedObservation
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> from torchrl_delay.transforms import ArrivedReward
        >>> delayed = DelayedObservation(ConstantDelay(2), info=["warmup", "return"])
        >>> env = TransformedEnv(StepIndexEnv(episode_length=5),
        ...                      Compose(delayed, ArrivedReward()))
        >>> data = env.rollout(10)  # stops at the episode's end, after step 4
        >>> data["next", "reward"].flatten().tolist()
        [0.0, 1.0, 2.0, 3.0, 4.0]
        >>> data["next", "arrived_reward"].flatten().tolist()
        [0.0, 0.0, 0.0, 1.0, 9.0]
    """

    #: the privileged entry's name at the default key
    #: ([`privileged_keys`][torchrl_delay.transforms.arrived_reward.ArrivedReward.privileged_keys])
    privileged_defaults: tuple[str, ...] = ("true_return",)

    @property
    def privileged_keys(self) -> list[NestedKey]:
        """The entries a policy must not read: the true return so far."""
        return [self.true_return_key]

    def __init__(self, return_key: NestedKey = "delay_return",
                 out_key: NestedKey = "arrived_reward",
                 true_return_key: NestedKey = "true_return",
                 delivered_key: NestedKey = "delivered_return",
                 terminated_key: NestedKey = "terminated") -> None:
        super().__init__(in_keys=[return_key],
                         out_keys=[out_key, true_return_key, delivered_key])
        self.return_key, self.out_key = return_key, out_key
        self.true_return_key, self.delivered_key = true_return_key, delivered_key
        self.terminated_key = terminated_key

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.return_key not in observation_spec.keys(True, True):
            raise KeyError(
                f"return_key: {self.return_key!r} is not an observation of the environment; "
                "put ArrivedReward after DelayedObservation(..., info=[..., 'return'])"
            )
        spec = observation_spec[self.return_key]
        for key in (self.out_key, self.true_return_key, self.delivered_key):
            observation_spec[key] = Unbounded(shape=spec.shape, dtype=spec.dtype,
                                              device=spec.device)
        return observation_spec

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        delivered = tensordict_reset.get(self.return_key)
        zeros = torch.zeros_like(delivered)
        previous = None if tensordict is None else tensordict.get(self.true_return_key, None)
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if previous is None or reset is None:
            true_return = zeros
        else:  # a partial reset: the other environments keep their return
            true_return = torch.where(reset.reshape(previous.shape), zeros, previous)
        tensordict_reset.set(self.true_return_key, true_return)
        tensordict_reset.set(self.delivered_key, delivered.clone())
        tensordict_reset.set(self.out_key, zeros)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
              ) -> TensorDictBase:
        if self.return_key not in next_tensordict.keys(True):
            raise KeyError(f"return_key: {self.return_key!r} is not in the step's data; put "
                           "ArrivedReward after DelayedObservation(..., info=[..., 'return'])")
        reward = next_tensordict.get(self.parent.reward_key)
        true_return = tensordict.get(self.true_return_key) + reward
        delivered_before = tensordict.get(self.delivered_key)
        delivered = next_tensordict.get(self.return_key)
        terminated = next_tensordict.get(self.terminated_key).reshape(delivered.shape)
        arrived = torch.where(terminated, true_return, delivered) - delivered_before
        next_tensordict.set(self.true_return_key, true_return)
        next_tensordict.set(self.delivered_key, delivered.clone())
        next_tensordict.set(self.out_key, arrived)
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "ArrivedReward cannot be called on a tensordict by itself: it adds the rewards that "
            "arrive at each step of an env, after DelayedObservation(..., info=[..., "
            "'return']): TransformedEnv(env, Compose(DelayedObservation(...), "
            "ArrivedReward())); data a collector wrote from such an env already holds them"
        )
