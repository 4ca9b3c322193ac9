"""Guards that keep a policy from reading the true current state."""

from __future__ import annotations

from collections.abc import Iterable

from tensordict.utils import NestedKey

__all__ = ["check_policy_keys"]


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def check_policy_keys(policy_or_keys: object, true_group: str = "true") -> list[NestedKey]:
    """Raises ``ValueError`` if a policy input key reaches the true state or the future.

    Accepts a TensorDict module (anything with ``in_keys``) or an iterable of keys. Refused:
    keys under ``true_group`` (the simulator's current state, for learners only) and keys
    under ``"next"``. Returns the checked keys.
    """
    keys: Iterable[NestedKey] = getattr(policy_or_keys, "in_keys", policy_or_keys)
    keys = list(keys)
    for key in keys:
        parts = _as_tuple(key)
        if true_group in parts or parts[0] == "next":
            raise ValueError(
                f"policy in_keys must not read {key!r}: entries under {true_group!r} hold the "
                "true current state and entries under 'next' the future; a delayed agent may "
                "read only what has arrived (e.g. 'observation', 'action_history', "
                "'augmented_state')."
            )
    return keys
