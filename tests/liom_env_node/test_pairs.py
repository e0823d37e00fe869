"""Tests of liom_env_node.pairs: two opponent policies playing each other."""

from __future__ import annotations

import numpy as np
import pytest

from liom_env_node.environments import builtin_environment
from liom_env_node.opponents import OpponentPolicy
from liom_env_node.pairs import UniformRandomPolicy, play_pair


class Recorder(OpponentPolicy):
    """Stands still and remembers the observation widths it was given."""

    def __init__(self) -> None:
        self.widths: list[int] = []

    def act(self, observation, state, rng):
        """Record and stay."""
        self.widths.append(observation.shape[1])
        return np.zeros((observation.shape[0], 2), np.int64), state


def test_the_controlled_seat_sees_the_opponent_layout() -> None:
    spec = builtin_environment('double_speaker_listener')
    controlled, opponent = Recorder(), Recorder()
    result = play_pair(spec, controlled, opponent, episodes=3, seed=0)
    assert set(controlled.widths) == {16}
    assert set(opponent.widths) == {16}
    assert result.returns.shape == (3, 2)
    np.testing.assert_array_equal(result.returns[:, 0], result.returns[:, 1])  # shared reward
    assert result.observations.shape == (3 * 25, 16)


def test_random_foraging_pairs_load_little_food() -> None:
    spec = builtin_environment('level_based_foraging')
    random = UniformRandomPolicy((6,))
    result = play_pair(spec, random, random, episodes=200, seed=1)
    assert result.team_return.shape == (200,)
    assert 0.0 <= result.team_return.mean() < 0.1
    assert result.returns.min() >= 0.0


def test_same_seed_same_episodes() -> None:
    spec = builtin_environment('level_based_foraging')
    random = UniformRandomPolicy((6,))
    first = play_pair(spec, random, random, episodes=20, seed=2)
    second = play_pair(spec, random, random, episodes=20, seed=2)
    np.testing.assert_array_equal(first.returns, second.returns)


def test_environments_whose_agents_differ_cannot_seat_an_opponent_policy() -> None:
    spec = builtin_environment('speaker_listener')
    with pytest.raises(
        ValueError, match="'speaker_listener' cannot seat an opponent policy in the controlled seat"
    ):
        play_pair(spec, UniformRandomPolicy((5,)), UniformRandomPolicy((5,)), episodes=1, seed=0)
