"""Guards that keep a policy from reading the true current state."""

from __future__ import annotations

from collections.abc import Iterable

from tensordict.utils import NestedKey
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.transforms import Compose, Transform

__all__ = ["check_policy_keys", "true_state_keys"]


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def _transforms(transform: Transform) -> Iterable[Transform]:
    if isinstance(transform, Compose):
        for inner in transform.transforms:
            yield from _transforms(inner)
    else:
        yield transform


def true_state_keys(env: EnvBase) -> list[NestedKey]:
    """The keys under which the delay transforms of ``env`` keep the true current state."""
    from torchrl_delay.transforms import DelayedObservation

    keys: list[NestedKey] = []
    while isinstance(env, TransformedEnv):
        for transform in _transforms(env.transform):
            if isinstance(transform, DelayedObservation):
                keys.extend(transform.true_keys)
        env = env.base_env
    return keys


def check_policy_keys(
    policy_or_keys: object, env: EnvBase | None = None, true_prefix: str = "true_"
) -> list[NestedKey]:
    """Raises ``ValueError`` if a policy input key reaches the true state or the future.

    Accepts a TensorDict module (anything with ``in_keys``) or an iterable of keys. Refused:
    the true-state keys of ``env``'s delay transforms (or, without ``env``, any key whose last
    part starts with ``true_prefix``) and keys under ``"next"``. Returns the checked keys.
    """
    keys = list(getattr(policy_or_keys, "in_keys", policy_or_keys))
    forbidden = None if env is None else {_as_tuple(k) for k in true_state_keys(env)}
    for key in keys:
        parts = _as_tuple(key)
        reads_true = (
            parts in forbidden if forbidden is not None else parts[-1].startswith(true_prefix)
        )
        if reads_true or parts[0] == "next":
            raise ValueError(
                f"policy in_keys must not read {key!r}: it holds the true current state or the "
                "future, which a delayed agent cannot know. Read what has arrived instead "
                "(e.g. 'observation', 'action_history', 'augmented_state')."
            )
    return keys
