"""Discrete action spaces and the checks applied to every action."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from liom_env_node.actions import action_sizes, check_action, check_actions, describe_sizes


@pytest.mark.parametrize(
    ('space', 'sizes'),
    [
        (spaces.Discrete(5), (5,)),
        (spaces.MultiDiscrete([5, 5]), (5, 5)),
        (spaces.MultiDiscrete([2, 3, 4]), (2, 3, 4)),
    ],
)
def test_action_sizes_of_discrete_spaces(space, sizes):
    assert action_sizes(space, 'a') == sizes


@pytest.mark.parametrize(
    'space',
    [
        spaces.Discrete(5, start=1),
        spaces.MultiDiscrete([5, 5], start=[1, 0]),
        spaces.MultiDiscrete(np.array([[2, 2], [2, 2]])),
        spaces.Box(-1.0, 1.0, shape=(2,)),
    ],
)
def test_action_sizes_rejects_what_the_learner_cannot_act_in(space):
    with pytest.raises(
        ValueError, match=r'(?s)robot: action space .* is not supported; use Discrete\(n\) or a 1-D'
    ):
        action_sizes(space, 'robot')


def test_describe_sizes_names_spaces_like_gymnasium():
    assert describe_sizes((6,)) == 'Discrete(6)'
    assert describe_sizes((5, 5)) == 'MultiDiscrete([5, 5])'


def test_check_actions_returns_int64_rows():
    actions = check_actions('a', np.array([[1, 4], [0, 2]], dtype=np.uint8), (5, 5), 2)
    assert actions.dtype == np.int64
    np.testing.assert_array_equal(actions, [[1, 4], [0, 2]])


@pytest.mark.parametrize(
    ('actions', 'match'),
    [
        (
            np.array([[1, 5]]),
            r'a: action \[1, 5\] \(copy 0\) is outside the action space MultiDiscrete\(\[5, 5\]\)',
        ),
        (
            np.array([[1, 2, 3]]),
            r'a: actions of shape \(1, 3\) do not fit MultiDiscrete\(\[5, 5\]\) for 1 copies',
        ),
        (
            np.array([[True, False]]),
            r'a: actions must be integers for MultiDiscrete\(\[5, 5\]\), got dtype bool',
        ),
        ([[1, 2], [3, 4]], r'a: actions of shape \(2, 2\) do not fit .* expected shape \(1, 2\)'),
    ],
)
def test_check_actions_rejects_bad_batches(actions, match):
    with pytest.raises(ValueError, match=match):
        check_actions('a', actions, (5, 5), 1)


@pytest.mark.parametrize(
    ('space', 'action', 'match'),
    [
        (spaces.Discrete(3), 3, r'outside the action space Discrete\(3\)'),
        (spaces.Discrete(3), np.int64(-1), r'outside the action space Discrete\(3\)'),
        (spaces.Discrete(3), None, r'a: action None is outside'),
        (
            spaces.MultiDiscrete([2, 2]),
            [0, 1, 1],
            r'has shape \(3,\); the action space MultiDiscrete\(\[2 2\]\) needs',
        ),
    ],
)
def test_check_action_rejects_bad_single_actions(space, action, match):
    with pytest.raises(ValueError, match=match):
        check_action('a', action, space)
