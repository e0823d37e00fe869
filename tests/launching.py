"""Running ``liom launch`` as a subprocess and reading its summary lines (shared by the test modules)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

from liom_trainer.launch import read_summaries


def run_launch(argv: list[str], log_dir: Path, timeout_s: float) -> dict[str, dict[str, Any]]:
    """Run ``liom launch <argv>`` to its end; return each process's exit code and summary by name.

    Raises:
        AssertionError: The command failed (its output is in the message).
    """
    done = subprocess.run(
        [sys.executable, '-m', 'liom_trainer.cli', 'launch', *argv, '--log-dir', str(log_dir)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return read_summaries(done.stdout)
