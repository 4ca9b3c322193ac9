"""The refusal every config check raises: one line that names the key and what is allowed."""

from __future__ import annotations

from typing import Any, NoReturn

__all__ = ["ConfigError", "check_choice", "check_int", "fail"]


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the key."""


def fail(key: str, got: Any, allowed: str) -> NoReturn:
    raise ConfigError(f"{key}: got {got!r}; allowed: {allowed}")


def check_int(key: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        fail(key, value, f"an integer >= {low}")


def check_choice(key: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        fail(key, value, ", ".join(allowed))
