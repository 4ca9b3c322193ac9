"""Delayed-SAC's pieces: a one-step dynamics model, its rollout over the action history, and
the policy that acts on the predicted current state.

What it follows: delayed-Q of Derman, Dalal and Mannor ("Acting in Delayed Environments
with Non-Stationary Markov Policies", ICLR 2021) estimates the current state by applying a
forward model f(s, a) -> s' recursively, from the last usable state over the actions sent
since, and acts with a policy of the original (delay-free) state space on that estimate.
Kim et al. (BPQL, NeurIPS 2023) adapted it to continuous actions with SAC ("delayed-SAC");
the conservative-agent paper uses that adaptation as its model-based baseline. Here:

- ``DynamicsModel``: an MLP that predicts the state change, f(s, a) = s + g(s, a), trained by
  squared-error regression ([`DynamicsLoss`][torchrl_delay.objectives.DynamicsLoss]) on the same
  causal replay as the agent, whose transitions are released only once observed.
- ``predict_state``: ŝ_t = f(... f(f(s_u, a_u), a_{u+1}) ..., a_{t-1}), vectorised over the
  batch; the loop runs over the (at most Δmax) history steps, which are sequential by nature.
  The normal agent's view has a per-environment age t - u; the conservative agent's a
  constant Δmax.
- ``PredictiveActor``: the policy. It reads only the agent's view (x_t, and the age when it
  varies), predicts ŝ_t and acts with the SAC actor's tanh-Gaussian on it.

Where it departs: Derman et al. learn a tabular or a deterministic model for discrete
actions; the model here is deterministic too (no ensemble, no uncertainty), trained online
with one update per SAC update on the same minibatch, as in BPQL's delayed-SAC baseline.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import MLP, ProbabilisticActor

from torchrl_delay.fast_modules import TanhGaussian

__all__ = ["DynamicsModel", "PredictiveActor", "predict_state"]


class DynamicsModel(nn.Module):
    """f(s, a) = s + g(s, a), with g a ReLU MLP (predicting the change is easier to fit)."""

    def __init__(self, state_size: int, action_size: int, hidden: Sequence[int] = (256, 256)):
        super().__init__()
        if state_size <= 0 or action_size <= 0:
            raise ValueError(
                f"state_size and action_size must be positive; got {state_size}, {action_size}"
            )
        self.state_size, self.action_size = state_size, action_size
        self.change = MLP(in_features=state_size + action_size, out_features=state_size,
                          num_cells=[int(w) for w in hidden], activation_class=nn.ReLU)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return state + self.change(torch.cat([state, action], -1))


def predict_state(
    model: nn.Module, state: torch.Tensor, actions: torch.Tensor,
    age: torch.Tensor | int | None = None,
) -> torch.Tensor:
    """Rolls ``model`` from s_u over the last ``age`` actions of ``actions``.

    Args:
        model: f(state, action) -> next state, batched.
        state: s_u, shape (B, S).
        actions: the action history a_{t-H}, ..., a_{t-1}, oldest first, shape (B, H, A).
        age: t - u, shape (B,) or (B, 1), or an int; default H (the conservative view).
            Only the last ``age`` actions (a_u, ..., a_{t-1}) are applied.

    Returns:
        ŝ_t, shape (B, S): ``age`` applications of the model.
    """
    length = actions.shape[-2]
    if age is None or isinstance(age, int):
        steps = length if age is None else age
        if not 0 <= steps <= length:
            raise ValueError(f"age must be in [0, {length}] (the history length); got {steps}")
        prediction = state
        for index in range(length - steps, length):
            prediction = model(prediction, actions[..., index, :])
        return prediction
    age = age.reshape(-1, 1)
    prediction = state
    for index in range(length):
        applies = age >= length - index  # a_{t-H+index} is one of a_u, ..., a_{t-1}
        if bool(applies.any()):
            prediction = torch.where(applies, model(prediction, actions[..., index, :]),
                                     prediction)
    return prediction


class PredictiveActor(TensorDictModuleBase):
    """Acts with a state-space SAC actor on the state the model predicts from x_t.

    Args:
        actor: a [`make_actor`][torchrl_delay.models.make_actor] actor on the original state (its
            parameters are shared, not copied, so training it changes this policy).
        model: the [`DynamicsModel`][torchrl_delay.model_based.DynamicsModel] (shared too).
        state_size: the size of s_u at the front of x_t.
        history_length: H, the number of actions in x_t after s_u.
        augmented_key: where x_t is read (``"augmented_state"``).
        age_key: where the age t - u is read, or None for the conservative view (age H).
        prediction_key: where ŝ_t is written, for inspection.

    Same exploration contract as [`FastTanhActor`][torchrl_delay.models.FastTanhActor]: a sample
    under ``ExplorationType.RANDOM``, the squashed mean otherwise.
    """

    def __init__(
        self, actor: ProbabilisticActor, model: DynamicsModel, state_size: int,
        history_length: int, augmented_key: NestedKey = "augmented_state",
        age_key: NestedKey | None = None, prediction_key: NestedKey = "predicted_state",
    ) -> None:
        super().__init__()
        head = TanhGaussian.from_actor(actor, actor.module[0].in_keys[0])
        if head is None:
            raise ValueError("actor: PredictiveActor takes the actors make_actor builds")
        self._head, self.actor, self.model = head, actor, model
        self.state_size, self.history_length = state_size, history_length
        self.age_key = age_key
        self.in_keys = [augmented_key] + ([] if age_key is None else [age_key])
        self.out_keys = [actor.out_keys[-1], prediction_key]

    def predict(self, tensordict: TensorDictBase) -> torch.Tensor:
        augmented = tensordict.get(self.in_keys[0])
        batch = augmented.shape[:-1]
        flat = augmented.reshape(-1, augmented.shape[-1])
        state = flat[:, : self.state_size]
        actions = flat[:, self.state_size :].reshape(flat.shape[0], self.history_length, -1)
        age = None if self.age_key is None else tensordict.get(self.age_key).reshape(-1)
        return predict_state(self.model, state, actions, age).reshape(*batch, -1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        prediction = self.predict(tensordict)
        mode = exploration_type()
        if mode is not None and mode != ExplorationType.RANDOM:
            action = self._head.mode(prediction)
        else:
            action, _ = self._head.sample(prediction)
        tensordict.set(self.out_keys[0], action)
        tensordict.set(self.out_keys[1], prediction)
        return tensordict
