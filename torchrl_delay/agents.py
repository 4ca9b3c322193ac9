"""One-line constructors for the agents of the paper, as transforms.

Each returns a [`DelayedObservation`][torchrl_delay.transforms.DelayedObservation] configured for
one way of using delayed states; compose it with ``TransformedEnv`` like any TorchRL transform.
"""

from __future__ import annotations

from torchrl_delay.delays import ConstantDelay, DelayProcess
from torchrl_delay.transforms import DelayedObservation

__all__ = ["conservative_agent", "constant_delay_agent", "latest_agent", "normal_agent"]


def conservative_agent(
    delay: DelayProcess, max_delay: int | None = None, late: str = "raise", **kwargs
) -> DelayedObservation:
    """Uses s_{t-Δ} at every t >= Δ (Δ = ``max_delay``, default the process's maximum).

    Examples:
        ``StepIndexEnv``'s observation is its own step index, so what the policy sees names
        the state it is: with Δ = 3, s_{t-3} from t = 3 on, zeros during the warm-up.

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import UniformDelay, conservative_agent
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = TransformedEnv(StepIndexEnv(), conservative_agent(UniformDelay(1, 3)))
        >>> data = env.rollout(7)
        >>> data["true_observation"].flatten().tolist()  # s_t, for a learner's critic only
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        >>> data["observation"].flatten().tolist()  # s_{t-3}, what the policy sees
        [0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0]
        >>> data["delay_warmup"].flatten().tolist()  # t < 3: the no-op is executed
        [True, True, True, False, False, False, False]
    """
    return DelayedObservation(delay, "conservative", max_delay=max_delay, late=late, **kwargs)


def constant_delay_agent(delay: int, **kwargs) -> DelayedObservation:
    """The constant-delay MDP with Δ = ``delay`` (the paper's BPQL baseline).

    Examples:
        The augmented state x_t = (s_{t-2}, a_{t-2}, a_{t-1}) holds the executed actions:
        the no-op during the warm-up t < 2, the policy's actions after it.

        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import constant_delay_agent
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = TransformedEnv(StepIndexEnv(), constant_delay_agent(2))
        >>> actions = iter(torch.arange(1.0, 6.0).div(8).unsqueeze(-1))  # 0.125, 0.25, ...
        >>> data = env.rollout(5, lambda td: td.set("action", next(actions)))
        >>> data["action"].flatten().tolist()  # what the environment executed
        [0.0, 0.0, 0.375, 0.5, 0.625]
        >>> data["augmented_state"][4].tolist()  # x_4 = (s_2, a_2, a_3)
        [2.0, 0.375, 0.5]
    """
    return DelayedObservation(ConstantDelay(delay), "conservative", max_delay=delay, **kwargs)


def normal_agent(delay: DelayProcess, **kwargs) -> DelayedObservation:
    """Uses states in generation order, at most one new state a step (Definition 1).

    Examples:
        Even states arrive one step late, odd ones at once; the normal agent still uses them
        in generation order (``delay_used_step`` is u_t, -1 while nothing is usable):

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import TraceDelay, normal_agent
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> transform = normal_agent(TraceDelay([1, 0]), info=["warmup", "used_step"])
        >>> data = TransformedEnv(StepIndexEnv(), transform).rollout(6)
        >>> data["delay_used_step"].flatten().tolist()
        [-1, 0, 1, 2, 3, 4]
        >>> data["state_age"].flatten().tolist()  # t - u_t
        [0, 1, 1, 1, 1, 1]
    """
    return DelayedObservation(delay, "normal", **kwargs)


def latest_agent(delay: DelayProcess, **kwargs) -> DelayedObservation:
    """Uses the most recently generated state that has arrived (DC/AC's rule).

    Examples:
        Even states arrive one step late, odd ones at once: each odd state overtakes the
        even one before it (``delay_used_step`` is u_t, -1 while nothing is usable):

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import TraceDelay, latest_agent
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> transform = latest_agent(TraceDelay([1, 0]), info=["warmup", "used_step"])
        >>> data = TransformedEnv(StepIndexEnv(), transform).rollout(6)
        >>> data["delay_used_step"].flatten().tolist()
        [-1, 1, 1, 3, 3, 5]
        >>> transform.skipped_states.tolist()  # s_0, s_2 and s_4, never used
        [3]
    """
    return DelayedObservation(delay, "latest", **kwargs)
