"""The user's mistakes: one line that names the key (or the file) and what is allowed.

Every refusal the library makes of something the user can fix is a `UserError`: a
config value ([`ConfigError`][torchrl_delay.checks.ConfigError]), a run folder in use, a file that
cannot be written. The command-line entry points print it as one line on stderr and exit non-zero
(`report_user_errors`); a traceback is kept for bugs, and for user errors too when
``TORCHRL_DELAY_TRACEBACK=1`` is set.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

__all__ = ["TRACEBACK_VARIABLE", "ConfigError", "Interrupted", "UserError", "WriteError",
           "check_choice", "check_int", "fail", "report_user_errors"]

#: set to 1 to see the traceback of a user error too
TRACEBACK_VARIABLE = "TORCHRL_DELAY_TRACEBACK"


class UserError(Exception):
    """Something the user fixes; its message is one line that says what and how."""

    exit_code = 2


class ConfigError(UserError, ValueError):
    """A configuration value that cannot be used; the message names the key."""


class WriteError(UserError, OSError):
    """A file that could not be written (a full disk, a read-only folder); the message
    names the file and leaves no partial file behind."""


class Interrupted(UserError):
    """Training stopped by Ctrl-C; nothing is lost past the last checkpoint."""

    exit_code = 130


@contextmanager
def report_user_errors() -> Iterator[None]:
    """Turns a `UserError` (and Ctrl-C) in the block into one line on stderr and its
    exit code; with ``TORCHRL_DELAY_TRACEBACK=1`` the error propagates with its traceback."""
    try:
        yield
    except (UserError, KeyboardInterrupt) as error:
        if os.environ.get(TRACEBACK_VARIABLE) == "1":
            raise
        if isinstance(error, KeyboardInterrupt):
            error = Interrupted("interrupted; nothing was saved past the last checkpoint")
        print(f"error: {error}", file=sys.stderr)
        sys.exit(error.exit_code)


def fail(key: str, got: Any, allowed: str) -> NoReturn:
    raise ConfigError(f"{key}: got {got!r}; allowed: {allowed}")


def check_int(key: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        fail(key, value, f"an integer >= {low}")


def check_choice(key: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        fail(key, value, ", ".join(allowed))
