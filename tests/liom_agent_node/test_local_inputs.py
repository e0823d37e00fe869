"""The encoder's per-step input: which parts of the local history it holds, and in what order."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from liom_agent_node.local_inputs import LocalInputs

OBSERVATION_DIM = 3
ACTION_SIZES = (2, 3)
OBSERVATION = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
PREVIOUS_ACTION = np.array([[0.0, 1.0, 0.0, 0.0, 1.0], [1.0, 0.0, 1.0, 0.0, 0.0]], np.float32)
PREVIOUS_REWARD = np.array([7.0, -8.0], np.float32)


@pytest.mark.parametrize(
    ('inputs', 'dim', 'expected'),
    [
        (
            LocalInputs(),
            9,
            [[1, 2, 3, 0, 1, 0, 0, 1, 7], [4, 5, 6, 1, 0, 1, 0, 0, -8]],
        ),
        (
            LocalInputs(reward=False),
            8,
            [[1, 2, 3, 0, 1, 0, 0, 1], [4, 5, 6, 1, 0, 1, 0, 0]],
        ),
        (
            LocalInputs(action=False),
            4,
            [[1, 2, 3, 7], [4, 5, 6, -8]],
        ),
        (
            LocalInputs(observation=False),
            6,
            [[0, 1, 0, 0, 1, 7], [1, 0, 1, 0, 0, -8]],
        ),
        (LocalInputs(action=False, reward=False), 3, [[1, 2, 3], [4, 5, 6]]),
        (LocalInputs(observation=False, reward=False), 5, [[0, 1, 0, 0, 1], [1, 0, 1, 0, 0]]),
        (LocalInputs(observation=False, action=False), 1, [[7], [-8]]),
    ],
    ids=['obs+act+rew', 'obs+act', 'obs+rew', 'act+rew', 'obs', 'act', 'rew'],
)
def test_dim_and_layout(inputs, dim, expected):
    assert inputs.dim(OBSERVATION_DIM, ACTION_SIZES) == dim
    built = inputs.build(OBSERVATION, PREVIOUS_ACTION, PREVIOUS_REWARD)
    assert built.shape == (2, dim)
    assert built.dtype == np.float32
    assert np.array_equal(built, np.array(expected, np.float32))


def test_default_reads_everything():
    assert LocalInputs() == LocalInputs(observation=True, action=True, reward=True)


def test_dim_counts_every_action_component():
    assert LocalInputs().dim(13, (5, 5)) == 24
    assert LocalInputs().dim(13, (5,)) == 19
    assert LocalInputs(observation=False, reward=False).dim(13, (2, 3, 4)) == 9


def test_build_keeps_leading_dimensions():
    built = LocalInputs().build(
        np.zeros((4, 2, 3), np.float32), np.ones((4, 2, 5), np.float32), np.full((4, 2), 2.0, np.float32)
    )
    assert built.shape == (4, 2, 9)
    assert np.array_equal(built[..., -1], np.full((4, 2), 2.0, np.float32))


def test_reading_nothing_is_refused():
    with pytest.raises(ValueError, match='at least one of observation, action and reward'):
        LocalInputs(observation=False, action=False, reward=False)


def test_local_inputs_are_frozen():
    inputs = LocalInputs()
    with pytest.raises(dataclasses.FrozenInstanceError):
        inputs.reward = False  # type: ignore[misc]
