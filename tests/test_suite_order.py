"""The suite hands its files to the workers longest first (tests/suite_order.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from tests.conftest import REPO

LEARNING_FILE = 'tests/liom_trainer/test_learning_default_preset.py'


def collected(paths: list[str], cwd: Path) -> list[str]:
    """The node ids ``pytest --collect-only`` lists for ``paths``, in its order."""
    done = subprocess.run(
        [sys.executable, '-m', 'pytest', '--collect-only', '-q', '-p', 'no:cacheprovider', *paths],
        cwd=cwd,
        env={**os.environ, 'PYTHONPATH': str(REPO)},
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return [line for line in done.stdout.splitlines() if '::' in line]


def test_files_are_ordered_by_their_longest_hang_guard_and_keep_their_own_order(tmp_path):
    files = {
        'test_a.py': 'def test_a1(): pass\ndef test_a2(): pass\n',
        'test_b.py': 'import pytest\n@pytest.mark.timeout(50)\ndef test_b1(): pass\n',
        'test_c.py': (
            'import pytest\n@pytest.mark.timeout(10)\ndef test_c1(): pass\n'
            '@pytest.mark.timeout(900)\ndef test_c2(): pass\ndef test_c3(): pass\n'
        ),
        'test_d.py': 'def test_d1(): pass\n',
        'conftest.py': textwrap.dedent(
            """
            from tests.suite_order import longest_first

            def pytest_collection_modifyitems(config, items):
                items[:] = longest_first(items, 30.0)
            """
        ),
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    order = [node.split('::')[1] for node in collected([str(tmp_path)], tmp_path)]
    # c (900 s) before b (50 s) before a and d (the 30 s default), each file's tests as written.
    assert order == ['test_c1', 'test_c2', 'test_c3', 'test_b1', 'test_a1', 'test_a2', 'test_d1']


def test_the_suite_collects_its_longest_file_first() -> None:
    # Given after a shorter file, the learning test's file is collected first all the same.
    files = [node.split('::')[0] for node in collected(['tests/test_install.py', LEARNING_FILE], REPO)]
    assert files[0] == LEARNING_FILE, files
    assert set(files) == {LEARNING_FILE, 'tests/test_install.py'}, files


def test_the_test_command_hands_out_files_in_collection_order() -> None:
    # Without --no-loadscope-reorder xdist hands out the files with most tests first, whatever
    # the collection order.
    command = [line for line in (REPO / 'scripts/test.sh').read_text().splitlines() if '-m pytest' in line]
    assert len(command) == 1, command
    assert '--dist loadfile --no-loadscope-reorder' in command[0], command
