"""One trainer per run directory: the lock's hold, its release, and a holder that dies."""

from __future__ import annotations

import subprocess
import sys

import pytest

from liom_trainer.run_lock import RunDirectoryBusyError, RunDirectoryLock

HOLDER = """
import sys
from pathlib import Path
from liom_trainer.run_lock import RunDirectoryLock
lock = RunDirectoryLock(Path(sys.argv[1]))
print('held', flush=True)
sys.stdin.readline()
"""


def test_a_held_directory_refuses_another_lock_until_released(tmp_path):
    first = RunDirectoryLock(tmp_path)
    with pytest.raises(RunDirectoryBusyError, match=rf'{tmp_path} is in use: another training'):
        RunDirectoryLock(tmp_path)
    first.release()
    assert not first.held
    first.release()  # idempotent
    with RunDirectoryLock(tmp_path) as again:
        assert again.held
    RunDirectoryLock(tmp_path).release()  # the block's end released it
    assert list(tmp_path.iterdir()) == []  # the lock adds no file to the run


def test_the_lock_of_a_killed_holder_goes_with_it(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, '-c', HOLDER, str(tmp_path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None
        assert holder.stdout.readline() == 'held\n'
        with pytest.raises(RunDirectoryBusyError):
            RunDirectoryLock(tmp_path)
    finally:
        holder.kill()
        holder.wait()
    with RunDirectoryLock(tmp_path) as lock:
        assert lock.held


def test_a_missing_directory_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match='gone'):
        RunDirectoryLock(tmp_path / 'gone')
