"""Tests of liom_trainer.config: step counts as users write them, and values it refuses."""

from __future__ import annotations

import pytest

from liom_trainer.cli import main
from liom_trainer.config import StepCountError, TrainConfig, step_count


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


@pytest.mark.parametrize(
    ('values', 'message'),
    [
        ({'vae_adam_beta1': 1.0}, r'vae_adam_beta1 must lie in \[0, 1\), got 1\.0'),
        ({'vae_adam_beta1': -0.1}, r'vae_adam_beta1 must lie in \[0, 1\), got -0\.1'),
        ({'vae_learning_rate': 0.0}, 'vae_learning_rate must be positive, got 0.0'),
        ({'gamma': 1.5}, r'gamma must lie in \[0, 1\], got 1\.5'),
        ({'opponent_set': 'unseen'}, "opponent_set must be one of training, held_out, got 'unseen'"),
    ],
)
def test_a_bad_configuration_value_is_refused_by_name(values, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(**values)


def test_a_configuration_stored_before_vae_adam_beta1_reads_as_torchs_default():
    stored = TrainConfig().to_json()
    del stored['vae_adam_beta1']
    assert TrainConfig.from_json(stored).vae_adam_beta1 == 0.9
