"""``liom input-scale``: the encoder gates' initial pre-activations, measured on real rollouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from liom_agent_node.encoder import OpponentEncoder
from liom_trainer.cli import main
from liom_trainer.config import TrainConfig
from liom_trainer.input_scale import TARGET_PREACTIVATION_STD, measure_preactivation, preactivation_std


def test_the_std_is_of_the_input_as_the_encoder_reads_it():
    torch.manual_seed(0)
    plain = OpponentEncoder(19, 15)
    torch.manual_seed(0)
    scaled = OpponentEncoder(19, 15, input_scale=10.0)
    rows = np.random.default_rng(0).normal(size=(500, 19)).astype(np.float32)
    # Uniform within 1/sqrt(128) has variance 1/384: 19 unit inputs give std sqrt(19/384).
    assert preactivation_std(plain, rows) == pytest.approx(np.sqrt(19 / 384), rel=0.05)
    assert preactivation_std(scaled, rows) == pytest.approx(10 * preactivation_std(plain, rows), rel=1e-5)


def test_a_measurement_suggests_the_scale_for_the_target():
    measured = measure_preactivation(TrainConfig(env='speaker_listener', encoder_input_scale=2.0), chunks=4)
    assert measured.rows == 4 * 5 * 10
    assert measured.input_scale == 2.0
    assert measured.suggested_scale == pytest.approx(2.0 * TARGET_PREACTIVATION_STD / measured.std)


@pytest.mark.parametrize(
    ('env', 'low', 'high'),
    [
        ('speaker_listener_mpe', 0.1, 0.25),
        ('double_speaker_listener_mpe', 0.1, 0.25),
        ('level_based_foraging_full_sight', 0.9, 2.0),
    ],
)
def test_the_particle_tasks_start_nearly_linear_and_foraging_does_not(env, low, high):
    measured = measure_preactivation(TrainConfig(env=env, encoder_input_scale=1.0), chunks=10)
    assert low < measured.std < high
    assert measured.suggested_scale == pytest.approx(TARGET_PREACTIVATION_STD / measured.std)


def test_fiom_measures_the_opponents_input():
    liom = measure_preactivation(TrainConfig(env='speaker_listener', method='liom'), chunks=2)
    fiom = measure_preactivation(TrainConfig(env='speaker_listener', method='fiom'), chunks=2)
    assert fiom.method == 'fiom'
    assert fiom.std != liom.std


@pytest.mark.parametrize(
    ('options', 'chunks', 'match'),
    [({'method': 'nom'}, 2, "method 'nom' has no encoder"), ({}, 0, 'chunks must be at least 1')],
)
def test_what_cannot_be_measured_is_refused(options, chunks, match):
    with pytest.raises(ValueError, match=match):
        measure_preactivation(TrainConfig(env='speaker_listener', **options), chunks=chunks)


def test_the_command_prints_the_std_and_the_scale(capsys):
    assert (
        main(['input-scale', '--env', 'speaker_listener', '--chunks', '2', '--encoder-input-scale', '2']) == 0
    )
    out = capsys.readouterr().out
    assert out.startswith('speaker_listener (liom, encoder input scale 2): ')
    assert '--encoder-input-scale' in out
    assert main(['input-scale', '--env', 'speaker_listener', '--method', 'nom']) == 2
    assert "method 'nom' has no encoder" in capsys.readouterr().err
