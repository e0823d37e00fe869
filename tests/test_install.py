import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from tests.conftest import REPO

INSTALL = REPO / 'scripts' / 'install.sh'
VENV = Path(sys.prefix)


def _run(
    *args: str, env: dict[str, str] | None = None, timeout: float = 600
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ['bash', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env={**os.environ, **(env or {})},
    )


def _state_snapshot(venv: Path) -> dict[str, float]:
    watched = [
        *(venv / '.liom-install').glob('*.hash'),
        venv / 'lib' / 'python3.11' / 'site-packages',
        venv / 'lib',
    ]
    return {str(p): p.stat().st_mtime_ns for p in watched}


def test_second_install_run_is_a_no_op():
    # The suite itself runs after scripts/install.sh, so this is at least the second run.
    before = _state_snapshot(VENV)
    result = _run(str(INSTALL), env={'LIOM_VENV': str(VENV)})
    assert result.returncode == 0, result.stderr
    steps = [
        line for line in result.stdout.splitlines() if line.startswith('install: ') and ': ready' not in line
    ]
    assert steps, result.stdout
    assert all(line.endswith('up to date') for line in steps), result.stdout
    assert _state_snapshot(VENV) == before


def test_install_refuses_a_missing_interpreter_naming_it():
    result = _run(
        str(INSTALL), env={'LIOM_PYTHON': 'python-that-does-not-exist', 'LIOM_VENV': '/nonexistent'}
    )
    assert result.returncode == 1
    assert 'no python-that-does-not-exist on PATH' in result.stderr


@pytest.mark.slow
def test_install_names_the_failing_step_and_shows_its_log(tmp_path):
    # A copy of the project whose lock pins a distribution no registry has.
    (tmp_path / 'scripts').mkdir()
    shutil.copy(INSTALL, tmp_path / 'scripts' / 'install.sh')
    pip_pin = next(
        line for line in (REPO / 'requirements.lock').read_text().splitlines() if line.startswith('pip==')
    )
    (tmp_path / 'requirements.lock').write_text(f'{pip_pin}\nliom-no-such-distribution==9.9.9\n')
    result = _run(str(tmp_path / 'scripts' / 'install.sh'), env={'LIOM_VENV': str(tmp_path / 'venv')})
    assert result.returncode == 1
    assert 'FAILED at step packages' in result.stderr
    assert 'liom-no-such-distribution' in result.stderr
    assert not (tmp_path / 'venv' / '.liom-install' / 'packages.hash').exists()
