"""The fault campaign's reading of node logs and its table (the faults themselves: tests/integration)."""

from __future__ import annotations

from pathlib import Path

import pytest

from liom_trainer.fault_campaign import FAULTS, Outcome, _failure, format_table, node_statuses


def test_the_statuses_of_each_incarnation_are_read_from_a_restarted_nodes_log(tmp_path: Path):
    log = tmp_path / 'env0.log'
    log.write_text(
        'LIOM_STATUS {"ticks": 3}\nLIOM_STATUS {"ticks": 7}\n\n--- restarted after exit code -9 ---\n'
        'something\nLIOM_STATUS {"ticks": 2}\nLIOM_STATUS {"ticks": 5'  # the last line is being written
    )
    assert node_statuses(log) == [{'ticks': 7}, {'ticks': 2}]
    assert node_statuses(tmp_path / 'missing.log') == [None]


def test_the_table_has_a_row_per_fault_and_marks_what_did_not_recover():
    outcomes = [
        Outcome(FAULTS[0], True, 2, 2, 'episodes', 3.94),
        Outcome(FAULTS[4], False, 1_200, 5_000, 'steps', None, detail='launch exit 1'),
    ]
    lines = format_table(outcomes).splitlines()
    assert len(lines) == 2 + len(outcomes)
    assert lines[2] == '| execute | kill -9 env0 | yes | 2 episodes | 2 | 3.9 s | 0 |'
    assert lines[3] == '| train | kill -9 trainer | **no** | 1,200 steps | 5,000 | n/a | 0 |'


@pytest.mark.parametrize(
    ('code', 'not_back', 'finished', 'detail', 'expected'),
    [
        (0, '', False, '', 'the run ended short of its episodes; last launch line: done'),
        (
            0,
            'the launch ended (exit 0) while waiting for progress of the restarted agent0',
            True,
            '',
            'the launch ended (exit 0) while waiting for progress of the restarted agent0; '
            'last launch line: done',
        ),
        (1, '', True, '3 episodes lost', 'launch exit 1; 3 episodes lost'),
    ],
)
def test_a_kill_that_did_not_recover_names_each_condition_that_failed(
    code, not_back, finished, detail, expected
):
    execute_kill = next(f for f in FAULTS if f.profile == 'execute' and f.target == 'agent0')
    assert _failure(execute_kill, code, not_back, finished, detail, 'starting\ndone\n') == expected
