"""Tests of liom_trainer.config: step counts as users write them."""

from __future__ import annotations

import pytest

from liom_trainer.cli import main
from liom_trainer.config import StepCountError, step_count


@pytest.mark.parametrize(
    ('text', 'steps'),
    [
        ('50000', 50_000),
        ('50_000', 50_000),
        ('5e4', 50_000),
        ('250k', 250_000),
        ('10M', 10_000_000),
        ('1.5m', 1_500_000),
        ('2G', 2_000_000_000),
        ('0', 0),
    ],
)
def test_step_counts_are_read_as_written(text, steps):
    assert step_count(text) == steps


@pytest.mark.parametrize('text', ['', 'ten', '1.5', '-5', '5x', 'M', 'nan', 'inf', '1e400'])
def test_what_is_not_a_whole_step_count_is_refused(text):
    with pytest.raises(StepCountError, match='is not a whole number of steps >= 0'):
        step_count(text)


def test_the_command_line_names_a_bad_step_count(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(['train', '--steps', '5x'])
    assert stopped.value.code == 2
    assert "argument --steps: '5x' is not a whole number of steps" in capsys.readouterr().err
