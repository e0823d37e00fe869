"""One trainer per run directory.

Two trainings writing the same run directory would interleave their evaluation rows and overwrite
each other's checkpoints, and neither would notice: a grid started twice, or a trainer node
started beside ``liom train`` on the same ``run_dir``. Whoever trains in a run directory holds an
exclusive ``flock(2)`` on the directory itself while it does. No file is added to the run, and the
kernel drops the lock when its holder exits, however it exits, so a killed run leaves nothing
stale behind for its resumption to clear.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from types import TracebackType

__all__ = ['RunDirectoryBusyError', 'RunDirectoryLock']


class RunDirectoryBusyError(ValueError):
    """The run directory is held by another training (a bad ``--run-dir`` / ``run_dir``)."""


class RunDirectoryLock:
    """An exclusive hold on a run directory, from construction until :meth:`release`.

    A context manager too. The hold belongs to this object's open directory: a second lock on the
    same directory fails also inside one process.
    """

    def __init__(self, run_dir: Path) -> None:
        """Hold ``run_dir`` (which must exist).

        Raises:
            RunDirectoryBusyError: Another holder has it.
        """
        self.run_dir = run_dir
        self._descriptor: int | None = os.open(run_dir, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(self._descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.release()
            msg = (
                f'{run_dir} is in use: another training is writing to it; '
                'wait for it to end or choose another run directory'
            )
            raise RunDirectoryBusyError(msg) from None

    @property
    def held(self) -> bool:
        """Whether this lock still holds its directory."""
        return self._descriptor is not None

    def release(self) -> None:
        """Let the directory go (closing the descriptor drops the lock); idempotent."""
        if self._descriptor is not None:
            os.close(self._descriptor)
            self._descriptor = None

    def __enter__(self) -> RunDirectoryLock:
        """The lock itself, held."""
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        """Release the directory."""
        self.release()
