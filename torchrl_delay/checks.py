"""The user's mistakes: one line that names the key (or the file) and what is allowed.

Every refusal the library makes of something the user can fix is a `UserError`: a
config value ([`ConfigError`][torchrl_delay.checks.ConfigError]), a run folder in use, a file that
cannot be written. The command-line entry points print it as one line on stderr and exit non-zero
(`report_user_errors`); a traceback is kept for bugs, and for user errors too when
``TORCHRL_DELAY_TRACEBACK=1`` is set.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

__all__ = ["TRACEBACK_VARIABLE", "ConfigError", "Interrupted", "OneLineParser", "UserError",
           "WriteError", "check_choice", "check_int", "fail", "first_lines",
           "report_user_errors"]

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


def first_lines(error: BaseException) -> str:
    """The first line of an error's message and of its cause's (a wrapper such as Hydra's
    says which input failed, its cause why), as one line."""
    lines = [str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__]
    cause = error.__cause__
    if cause is not None and str(cause).strip():
        lines.append(str(cause).strip().splitlines()[0])
    return "; ".join(lines)


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2), naming the
    argument; ``--help`` still shows the usage."""

    def error(self, message: str):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)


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
