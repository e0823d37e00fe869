"""Tests of liom_env_node.lockstep: ticks, keyed answers, refusals, episode ends and timeouts."""

from __future__ import annotations

import numpy as np
import pytest

from liom_env_node.arena import Arena
from liom_env_node.environments import builtin_environment
from liom_env_node.lockstep import Lockstep
from liom_env_node.pettingzoo_vector import make_vector_env


def lockstep(env: str = 'speaker_listener', copies: int = 3, seed: int = 0) -> Lockstep:
    spec = builtin_environment(env)
    return Lockstep(Arena(make_vector_env(spec, copies, seed), spec.make_opponents(), None, seed), seed)


def answer_all(ls: Lockstep, action: np.ndarray) -> dict[str, int]:
    tick = ls.tick
    copies = np.arange(ls.copies)
    return ls.answer(copies, tick.episode, tick.step, action)


def test_reset_starts_every_copy_at_step_zero() -> None:
    ls = lockstep()
    tick = ls.reset()
    np.testing.assert_array_equal(tick.step, 0)
    np.testing.assert_array_equal(tick.episode, 0)
    np.testing.assert_array_equal(tick.reward, 0.0)
    assert tick.finals is None
    assert tick.acted is None
    assert tick.started is not None
    np.testing.assert_array_equal(tick.started[0], [0, 1, 2])
    assert tick.observation.shape == (3, 13)
    assert tick.opponent_observation.shape == (3, 3)


def test_lockstep_steps_exactly_like_the_arena_it_wraps() -> None:
    ls = lockstep(copies=4, seed=5)
    spec = builtin_environment('speaker_listener')
    arena = Arena(make_vector_env(spec, 4, 5), spec.make_opponents(), None, 5)
    first = arena.reset(5)
    tick = ls.reset()
    np.testing.assert_array_equal(tick.observation, first.observation)
    rng = np.random.default_rng(0)
    for _ in range(60):
        action = rng.integers(5, size=(4, 1))
        assert answer_all(ls, action) == {}
        assert ls.complete
        tick = ls.step()
        expected = arena.step(action)
        np.testing.assert_array_equal(tick.observation, expected.result.observation)
        np.testing.assert_array_equal(tick.opponent_observation, expected.result.opponent_observation)
        assert tick.acted is not None
        np.testing.assert_array_equal(tick.acted[3], expected.opponent_action)
        np.testing.assert_array_equal(tick.episode, arena.episode)


def test_an_episode_end_publishes_its_final_observation_and_starts_the_next() -> None:
    ls = lockstep(copies=2)
    ls.reset()
    rewards = np.zeros(2)
    for t in range(25):
        answer_all(ls, np.zeros((2, 1), np.int64))
        tick = ls.step()
        if t < 24:
            assert tick.finals is None
            rewards += tick.reward
    assert tick.finals is not None
    np.testing.assert_array_equal(tick.finals.copy, [0, 1])
    np.testing.assert_array_equal(tick.finals.step, 25)
    np.testing.assert_array_equal(tick.finals.truncated, True)
    assert (tick.finals.reward < 0).all()
    np.testing.assert_array_equal(tick.episode, 1)
    np.testing.assert_array_equal(tick.step, 0)
    np.testing.assert_array_equal(tick.reward, 0.0)
    assert tick.started is not None
    np.testing.assert_array_equal(tick.started[1], [1, 1])


@pytest.mark.parametrize(
    ('copy', 'episode', 'step', 'action', 'reason'),
    [
        ([7], [0], [1], [[0]], 'unknown copy'),
        ([0], [0], [0], [[0]], 'stale'),
        ([0], [0], [2], [[0]], 'future'),
        ([0], [1], [0], [[0]], 'future'),
        ([0], [0], [1], [[5]], 'invalid action'),
        ([0], [0], [1], [[-1]], 'invalid action'),
        ([0, 0], [0, 0], [1, 1], [[0], [1]], 'duplicate'),
    ],
)
def test_answers_for_other_keys_are_refused_and_change_nothing(copy, episode, step, action, reason) -> None:
    ls = lockstep(copies=2)
    ls.reset()
    answer_all(ls, np.zeros((2, 1), np.int64))
    ls.step()  # now at step 1
    refused = ls.answer(np.array(copy), np.array(episode), np.array(step), np.array(action))
    assert refused == {reason: 1}
    assert ls.answered == (1 if reason == 'duplicate' else 0)


def test_a_second_answer_for_a_copy_is_a_duplicate() -> None:
    ls = lockstep(copies=2)
    ls.reset()
    assert ls.answer(np.array([1]), np.array([0]), np.array([0]), np.array([[2]])) == {}
    assert ls.answer(np.array([1]), np.array([0]), np.array([0]), np.array([[3]])) == {'duplicate': 1}
    with pytest.raises(RuntimeError, match='1 of 2 copies have not answered'):
        ls.step()


def test_a_timeout_truncates_every_episode_and_the_counter_goes_on() -> None:
    ls = lockstep('double_speaker_listener', copies=3)
    ls.reset()
    answer_all(ls, np.zeros((3, 2), np.int64))
    before = ls.step()
    tick = ls.truncate()
    assert tick.finals is not None
    np.testing.assert_array_equal(tick.finals.step, 1)
    np.testing.assert_array_equal(tick.finals.truncated, True)
    np.testing.assert_array_equal(tick.finals.observation, before.observation)
    assert tick.acted is None
    np.testing.assert_array_equal(tick.episode, 1)
    np.testing.assert_array_equal(tick.step, 0)
    answer_all(ls, np.zeros((3, 2), np.int64))
    assert ls.step().step.tolist() == [1, 1, 1]


def test_ticks_need_a_reset_first() -> None:
    with pytest.raises(RuntimeError, match='reset the lockstep arena first'):
        lockstep().tick  # noqa: B018
