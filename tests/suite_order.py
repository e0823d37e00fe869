"""The order the suite runs its files in: the files with the longest tests first.

pytest-xdist's ``--dist loadfile`` hands whole files to the workers as they free up. By default
it hands them out by test count, most first, which put the one-test file of the default-preset
learning test (the longest test by far) last: the suite then ended with one worker training and
the other idle beside it. With ``--no-loadscope-reorder`` (scripts/test.sh) it keeps the
collection order, which :func:`longest_first` sets.
"""

from __future__ import annotations

from collections.abc import Sequence

import pytest

__all__ = ['file_of', 'hang_guard_s', 'longest_first']


def file_of(item: pytest.Item) -> str:
    """The file part of the item's node id: xdist's unit of work under ``--dist loadfile``."""
    return item.nodeid.split('::', 1)[0]


def hang_guard_s(item: pytest.Item, default_s: float) -> float:
    """The item's ``timeout`` mark in seconds, or ``default_s`` (the configured timeout) without one."""
    mark = item.get_closest_marker('timeout')
    if mark is None or not mark.args:
        return default_s
    return float(mark.args[0])


def longest_first(items: Sequence[pytest.Item], default_s: float) -> list[pytest.Item]:
    """``items`` file by file, the file with the longest hang guard first; ties keep their order.

    Each hang guard is set at several times its test's duration, so the guards rank the files by
    cost without a second list of durations to keep up to date. Within a file the order stays as
    written: tests of one file may build on the ones before them.
    """
    rank: dict[str, float] = {}
    for item in items:
        rank[file_of(item)] = max(rank.get(file_of(item), 0.0), hang_guard_s(item, default_s))
    return sorted(items, key=lambda item: -rank[file_of(item)])
