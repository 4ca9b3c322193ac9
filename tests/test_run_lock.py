"""One trainer per run folder: the lock refuses a second trainer and dies with its holder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_training import TINY, _cfg

from torchrl_delay.training import train
from torchrl_delay.training.run_lock import RunInUseError, hold_run_lock, run_lock_holder


def test_the_lock_is_exclusive_and_released_on_exit_and_on_error(tmp_path):
    assert run_lock_holder(tmp_path) is None
    with hold_run_lock(tmp_path):
        assert run_lock_holder(tmp_path) == str(os.getpid())
        with pytest.raises(RunInUseError, match=f"pid {os.getpid()}.*another run_dir"), \
                hold_run_lock(tmp_path):
            pass
    assert run_lock_holder(tmp_path) is None
    with pytest.raises(KeyError), hold_run_lock(tmp_path):
        raise KeyError("boom")
    assert run_lock_holder(tmp_path) is None
    with hold_run_lock(tmp_path):  # free again
        pass


def test_a_second_trainer_of_the_same_run_folder_is_refused_before_it_writes(tmp_path):
    cfg = _cfg("algo=sac", f"run_dir={tmp_path}", *TINY)
    with hold_run_lock(tmp_path), pytest.raises(RunInUseError, match=str(tmp_path)):
        train(cfg)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.lock"]


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    code = (
        "import sys, time; from torchrl_delay.training.run_lock import hold_run_lock\n"
        f"with hold_run_lock({str(tmp_path)!r}):\n"
        "    print('held', flush=True); time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    assert run_lock_holder(tmp_path) == str(holder.pid)
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait(timeout=30)
    deadline = time.monotonic() + 10
    while run_lock_holder(tmp_path) is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert run_lock_holder(tmp_path) is None
    assert Path(tmp_path, "run.lock").exists()  # the file stays; only the lock went
