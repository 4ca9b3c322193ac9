"""One trainer per run folder: an advisory lock held for as long as a run trains.

Two processes training the same ``run_dir`` (a sweep and a hand-started multirun, or two
sweeps) would interleave their checkpoints and logs into a run that neither of them took.
`hold_run_lock` takes an exclusive ``flock`` on ``run_dir/run.lock`` and refuses,
naming the holder's pid, when another process has it. The kernel releases a ``flock`` when
its holder dies, even by SIGKILL, so a crashed run never leaves a stale lock behind (a pid
file would). A folder the lock created, left holding nothing but the lock (the run was
refused before writing anything), is removed with it, and so are the empty folders above it
that it made. POSIX only: ``fcntl`` is not
available on Windows.
"""

from __future__ import annotations

import fcntl
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from torchrl_delay.checks import ConfigError, UserError

__all__ = ["LOCK_NAME", "RunInUseError", "hold_run_lock", "run_lock_holder"]

LOCK_NAME = "run.lock"


class RunInUseError(UserError, RuntimeError):
    """Another live process is training this run folder."""


def _try_lock(handle, attempts: int = 1) -> bool:
    for attempt in range(attempts):
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if attempt + 1 < attempts:
                time.sleep(0.1)
            continue
        return True
    return False


def _holder_pid(path: Path) -> str:
    try:
        return path.read_text().strip() or "unknown"
    except OSError:
        return "unknown"


@contextmanager
def hold_run_lock(run_dir: Path) -> Iterator[None]:
    """Holds ``run_dir``'s lock for the ``with`` block; raises `RunInUseError`."""
    run_dir = Path(run_dir)
    created = not run_dir.exists()
    # the folders above it that this lock makes too (runs/<algo>/<env>/<delay>/), deepest first
    parents = []
    for parent in run_dir.absolute().parents:
        if parent.exists():
            break
        parents.append(parent)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:  # a read-only parent, or a file where a folder should be
        raise ConfigError(f"run_dir: cannot create {run_dir} ({error.strerror}: "
                          f"{error.filename}); choose a writable runs_root or run_dir") from None
    path = run_dir / LOCK_NAME
    with open(path, "a+") as handle:
        # a few tries: `run_lock_holder`'s probe holds the lock for an instant
        if not _try_lock(handle, attempts=5):
            raise RunInUseError(
                f"{run_dir} is being trained by another process (pid {_holder_pid(path)}); "
                "wait for it to end or choose another run_dir"
            )
        handle.truncate(0)
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        try:
            yield
        finally:
            handle.truncate(0)  # the lock itself goes with the file handle
            if created and [p.name for p in run_dir.iterdir()] == [LOCK_NAME]:
                path.unlink()  # a folder this lock made and nothing else wrote: not left
                run_dir.rmdir()
                for parent in parents:  # nor the empty folders it made above it
                    try:
                        parent.rmdir()
                    except OSError:  # another run's folder is in it now
                        break


def run_lock_holder(run_dir: Path) -> str | None:
    """The pid (as written) of the process training ``run_dir``, or None when nobody is."""
    path = Path(run_dir) / LOCK_NAME
    if not path.exists():
        return None
    with open(path, "a+") as handle:
        if _try_lock(handle):
            return None  # closing the handle releases the probe's lock
        return _holder_pid(path)
