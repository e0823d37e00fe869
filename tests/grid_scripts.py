"""A project tree holding one of the grid scripts of results/, and running it there."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from tests.conftest import REPO

__all__ = ['checkout', 'run_script']


def checkout(root: Path, script: str) -> Path:
    """``root`` as a project tree with ``results/SCRIPT``, the file it sources and the installed venv."""
    (root / 'results').mkdir(parents=True)
    for name in (script, 'grid_runs.sh'):
        shutil.copy(REPO / 'results' / name, root / 'results')
    (root / '.venv').symlink_to(REPO / '.venv')
    return root


def run_script(root: Path, script: str, *arguments: str, **environment: str) -> str:
    """Run ``results/SCRIPT`` in ``root`` with ``environment`` added to this one's; its stdout."""
    done = subprocess.run(
        ['bash', f'results/{script}', *arguments],
        cwd=root,
        env={**os.environ, **environment},
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout
