"""Guards that keep a policy from reading the true current state."""

from __future__ import annotations

from tensordict.utils import NestedKey
from torchrl.envs import EnvBase, TransformedEnv

__all__ = ["check_policy_keys", "privileged_keys", "true_state_keys"]


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def _declaring(env: EnvBase) -> list:
    """``env``'s transforms (its chain of ``TransformedEnv``, and a ``SerialEnv``'s first
    worker's: :func:`~torchrl_delay.transforms._common.transforms_of`) and its base env (a
    ``LinkEnv``) where they declare privileged entries."""
    from torchrl_delay.transforms._common import transforms_of

    base = env
    while isinstance(base, TransformedEnv):
        base = base.base_env
    owners = [base, *transforms_of(env)] if base is not None else transforms_of(env)
    return [owner for owner in owners if hasattr(type(owner), "privileged_keys")]


def true_state_keys(env: EnvBase) -> list[NestedKey]:
    """The keys under which the delay transforms of ``env`` keep the true current state (what
    a learner's critic may read, and a policy may not).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_delay import ConstantDelay, DelayedObservation, true_state_keys
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> env = TransformedEnv(StepIndexEnv(), DelayedObservation(ConstantDelay(2)))
        >>> true_state_keys(env)
        ['true_observation']
        >>> delayed = DelayedObservation(ConstantDelay(2), true_prefix="now_")
        >>> true_state_keys(TransformedEnv(StepIndexEnv(), delayed))
        ['now_observation']
    """
    return [key for owner in _declaring(env) for key in getattr(owner, "true_keys", [])]


def privileged_keys(env: EnvBase) -> list[NestedKey]:
    """Every entry the delay transforms of ``env`` declare a policy must not read: the true
    state, the delays drawn, the actuator's applied action, the true return.

    Examples:
        >>> from torchrl.envs import Compose, TransformedEnv
        >>> from torchrl_delay import ConstantDelay, DelayedAction, DelayedObservation
        >>> from torchrl_delay import privileged_keys
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> delays = Compose(DelayedAction(ConstantDelay(1)), DelayedObservation(ConstantDelay(2)))
        >>> privileged_keys(TransformedEnv(StepIndexEnv(), delays))
        ['actuator_action', 'true_observation']
    """
    return [key for owner in _declaring(env) for key in owner.privileged_keys]


def _default_privileged() -> dict[str, str]:
    """The privileged entries' default names -> the class that declares them."""
    from torchrl_delay.network.link_env import LinkEnv
    from torchrl_delay.transforms import ArrivedReward, DelayedAction, DelayedObservation

    declared: dict[str, str] = {}
    for cls in (DelayedObservation, DelayedAction, ArrivedReward, LinkEnv):
        for name in cls.privileged_defaults:
            declared.setdefault(name, cls.__name__)  # the first class that declares it
    return declared


def check_policy_keys(
    policy_or_keys: object, env: EnvBase | None = None, true_prefix: str = "true_"
) -> list[NestedKey]:
    """Raises ``ValueError`` if a policy input key reaches the true state, the future or
    another privileged entry.

    Accepts a TensorDict module (anything with ``in_keys``) or an iterable of keys. Refused,
    with or without ``env``: keys under ``"next"``, any key whose last part starts with
    ``true_prefix``, and the privileged entries' default names that the library's transforms
    declare (``delay_drawn``, ``actuator_action``, ``true_return``, ...); with ``env``, also
    every entry its transforms declare at the keys they were given
    ([`privileged_keys`][torchrl_delay.policy_keys.privileged_keys]). Returns the checked keys.

    Examples:
        >>> from torchrl_delay import check_policy_keys
        >>> check_policy_keys(["augmented_state"])  # what has arrived: allowed
        ['augmented_state']
        >>> check_policy_keys(["true_observation"])  # the true current state: refused
        Traceback (most recent call last):
        ...
        ValueError: policy in_keys must not read 'true_observation' (privileged, ...
        >>> check_policy_keys([("next", "observation")])  # the future: refused
        Traceback (most recent call last):
        ...
        ValueError: policy in_keys must not read ('next', 'observation') (privileged, ...

        A policy module is checked by its ``in_keys``:

        >>> from torchrl_delay import make_actor
        >>> from torchrl_delay.testing import StepIndexEnv
        >>> actor = make_actor("augmented_state", 4, StepIndexEnv().action_spec, hidden=(8,))
        >>> check_policy_keys(actor)
        ['augmented_state']
    """
    keys = getattr(policy_or_keys, "in_keys", policy_or_keys)
    keys = [keys] if isinstance(keys, str) else list(keys)  # one key, not its letters
    declared = {_as_tuple(k): "the environment's delay transforms"
                for k in (privileged_keys(env) if env is not None else [])}
    defaults = _default_privileged()
    for key in keys:
        parts = _as_tuple(key)
        owner = declared.get(parts) or defaults.get(parts[-1])
        if owner is None and parts[-1].startswith(true_prefix):
            owner = f"its name (prefix {true_prefix!r})"
        if owner is None and parts[0] == "next":
            owner = "its place under 'next'"
        if owner is not None:
            raise ValueError(
                f"policy in_keys must not read {key!r} (privileged, declared by {owner}): it "
                "holds the true current state, the future or what the delays drew, which a "
                "delayed agent cannot know. Read what has arrived instead (e.g. "
                "'observation', 'action_history', 'augmented_state')."
            )
    return keys
