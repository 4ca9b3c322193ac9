"""A run folder is the run's: which folders a run may train into, and the files it wrote.

A run trains into ``run_dir`` only when that folder is new, empty, or already a run folder
(its ``config.json`` is a run record). A folder holding anything else (a user's own files,
another program's ``config.json``) is refused, naming the folder and what it holds, before
anything is written into it: a run never overwrites a file it did not write.

Inside its folder a run writes files by name and records each name in ``run_files.json``
before the file is first written (`RunFiles`). A resume then touches only those:
the CSV rows a logger wrote after the last checkpoint are dropped from the recorded CSV
files alone (`drop_csv_rows_after`), and a CSV of the user's own beside them is left
as it is. In a run folder saved without a ``run_files.json``, the CSV files are those the
train loop's CSV logger writes, ``logs/scalars/<metric>.csv``, for the metrics the loop
logs (`OLD_RECORD_METRICS`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from torchrl_delay.checks import ConfigError
from torchrl_delay.training.checkpoint import atomic_write_json

__all__ = ["FILES_NAME", "LIBRARY_NAMES", "OLD_RECORD_METRICS", "RECORD_NAME", "RunFiles",
           "check_run_folder", "csv_log_name", "drop_csv_rows_after", "is_run_record"]

#: the run's record: the config it trains with (and its code's record)
RECORD_NAME = "config.json"
#: the names of the files the run wrote into its folder, relative to it
FILES_NAME = "run_files.json"
#: what the library may leave in a folder before its record is written: the lock a
#: process takes before it opens the run (`run_lock`)
LIBRARY_NAMES = frozenset({"run.lock"})
#: the train loop's logged metrics: the CSV files of a run folder with no ``run_files.json``
OLD_RECORD_METRICS = ("loss_actor", "loss_qvalue", "loss_value", "alpha", "entropy",
                      "loss_model", "model_error", "steps_used", "first_step_off_policy",
                      "loss_reconstruction", "loss_kl", "reconstruction_error",
                      "eval/return", "eval/return_std")
#: the keys every run record holds
_RECORD_KEYS = frozenset({"algo", "env", "delay", "seed", "total_frames"})


def is_run_record(path: Path) -> bool:
    """Whether ``path`` is a run record: a JSON object with a run config's keys."""
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(record, dict) and set(record) >= _RECORD_KEYS


def check_run_folder(run_dir: Path) -> None:
    """Refuses a ``run_dir`` that holds files this library did not write and no run record
    ([`ConfigError`][torchrl_delay.checks.ConfigError], naming the folder and some of its files).

    Reads only: a new folder, an empty one, one holding only the lock of a run that never
    wrote its record, and a run folder pass."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        if run_dir.exists():
            raise ConfigError(f"run_dir: {run_dir} is a file, not a folder; choose a new or "
                              "empty run_dir")
        return
    if (run_dir / RECORD_NAME).exists() and is_run_record(run_dir / RECORD_NAME):
        return
    foreign = sorted(p.name for p in run_dir.iterdir() if p.name not in LIBRARY_NAMES)
    if not foreign:
        return
    why = (f"its {RECORD_NAME} is not a run record" if RECORD_NAME in foreign
           else f"it holds no run record ({RECORD_NAME})")
    shown = ", ".join(foreign[:3]) + (f", ... ({len(foreign)} entries)" if len(foreign) > 3
                                      else "")
    raise ConfigError(f"run_dir: {run_dir} holds files this library did not write ({shown}) "
                      f"and {why}; a run trains only into a new or empty folder or its own "
                      "run folder: choose another run_dir")


class RunFiles:
    """The names of the files a run wrote into ``run_dir``, kept in ``run_files.json``.

    `claim` records names before their files are first written, so that a run killed
    at any moment has recorded every file it left."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / FILES_NAME
        self.recorded = self.path.exists()
        self.names: set[str] = set(self._read()) if self.recorded else set()
        if not self.recorded and (self.run_dir / RECORD_NAME).exists():
            # a run folder from before the record: its CSV logs are the loop's metrics'
            self.names = {name for name in map(csv_log_name, OLD_RECORD_METRICS)
                          if (self.run_dir / name).is_file()}

    def _read(self) -> list[str]:
        try:
            names = json.loads(self.path.read_text())["files"]
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
            raise ConfigError(f"{self.path}: not readable as the run's list of files; it is "
                              "damaged: restore it from a copy, or delete it (the run's CSV "
                              "logs are then taken to be logs/scalars/<metric>.csv)") from None
        return [str(name) for name in names]

    def claim(self, names: Iterable[str]) -> None:
        """Records ``names`` (relative to the run folder) as the run's."""
        new = set(names) - self.names
        if new or not self.recorded:
            self.names |= new | {FILES_NAME}
            atomic_write_json({"files": sorted(self.names)}, self.path)
            self.recorded = True

    def csv_files(self) -> list[Path]:
        """The run's CSV logs."""
        return [self.run_dir / name for name in sorted(self.names) if name.endswith(".csv")]


def csv_log_name(metric: str) -> str:
    """Where the train loop's CSV logger writes ``metric``, relative to the run folder."""
    return f"logs/scalars/{metric}.csv"


def drop_csv_rows_after(files: RunFiles, frames: int) -> None:
    """Forgets the rows the run's CSV logger wrote after ``frames`` (the checkpoint's), in the
    run's own CSV files only (the resumed run writes them again).

    TorchRL's ``CSVLogger`` appends ``step,value`` rows; without this, the steps between the
    checkpoint and the kill would appear twice. A line whose step does not parse is kept."""
    for path in files.csv_files():
        if not path.is_file():
            continue
        kept = [line for line in path.read_text().splitlines()
                if line and not _step_after(line, frames)]
        path.write_text("".join(f"{line}\n" for line in kept))


def _step_after(line: str, frames: int) -> bool:
    try:
        return int(float(line.split(",", 1)[0])) > frames
    except ValueError:
        return False
