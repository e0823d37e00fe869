"""The particle environments: mpe2-based references, and the batched implementations equal to them."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from liom_env_node.double_speaker_listener import DoubleSpeakerListener
from liom_env_node.double_speaker_listener_batched import BatchedDoubleSpeakerListener
from liom_env_node.particle_batched import BatchedParticleEnv
from liom_env_node.particle_reference import ParticleReferenceEnv
from liom_env_node.particles import HORIZON, ParticleState
from liom_env_node.speaker_listener import SpeakerListener
from liom_env_node.speaker_listener_batched import BatchedSpeakerListener

PAIRS = [
    pytest.param(SpeakerListener, BatchedSpeakerListener, id='speaker_listener'),
    pytest.param(DoubleSpeakerListener, BatchedDoubleSpeakerListener, id='double_speaker_listener'),
    pytest.param(
        functools.partial(SpeakerListener, cost='euclidean'),
        functools.partial(BatchedSpeakerListener, cost='euclidean'),
        id='speaker_listener_euclidean',
    ),
    pytest.param(
        functools.partial(DoubleSpeakerListener, cost='euclidean'),
        functools.partial(BatchedDoubleSpeakerListener, cost='euclidean'),
        id='double_speaker_listener_euclidean',
    ),
    pytest.param(
        functools.partial(SpeakerListener, integration='mpe'),
        functools.partial(BatchedSpeakerListener, integration='mpe'),
        id='speaker_listener_mpe',
    ),
    pytest.param(
        functools.partial(DoubleSpeakerListener, integration='mpe'),
        functools.partial(BatchedDoubleSpeakerListener, integration='mpe'),
        id='double_speaker_listener_mpe',
    ),
]

COSTS = {
    'squared': lambda delta: float(np.sum(np.square(delta))),
    'euclidean': lambda delta: float(np.linalg.norm(delta)),
}
"""Each goal cost computed directly from one offset."""


def public_action(env: ParticleReferenceEnv, agent: str, row: np.ndarray) -> Any:
    """Turn one batched action row into the action the PettingZoo env takes."""
    return row if env.action_space(agent).shape else int(row[0])


def references_at_reset(
    reference: Callable[[], ParticleReferenceEnv], seeds: range
) -> list[ParticleReferenceEnv]:
    envs = [reference() for _ in seeds]
    for env, seed in zip(envs, seeds, strict=True):
        env.reset(seed=seed)
    return envs


@pytest.mark.parametrize(('reference', 'batched'), PAIRS)
def test_reference_passes_the_pettingzoo_parallel_api_and_seed_tests(reference, batched):
    parallel_api_test(reference(), num_cycles=3 * HORIZON)
    parallel_seed_test(reference)


@pytest.mark.parametrize(('reference', 'batched'), PAIRS)
@pytest.mark.parametrize('block', range(4))
def test_batched_equals_reference_for_whole_episodes(reference, batched, block):
    copies = 64
    seeds = range(block * copies, (block + 1) * copies)
    references = references_at_reset(reference, seeds)
    env: BatchedParticleEnv = batched(copies, seed=block)
    env.set_state(ParticleState.concatenate([r.get_state() for r in references]))
    start_observation, start_opponent = env._observe()
    for i, ref in enumerate(references):
        observations, _ = ref.reset(seed=seeds[i])
        np.testing.assert_array_equal(start_observation[i], observations[ref.controlled_agent])
        np.testing.assert_array_equal(start_opponent[i], observations[ref.opponent_agent])
    rng = np.random.default_rng(block)
    sizes = env.spaces
    for t in range(HORIZON):
        action = rng.integers(
            sizes.controlled_action_sizes, size=(copies, len(sizes.controlled_action_sizes))
        )
        opponent = rng.integers(sizes.opponent_action_sizes, size=(copies, len(sizes.opponent_action_sizes)))
        step = env.step(action, opponent)
        for i, ref in enumerate(references):
            c, o = ref.controlled_agent, ref.opponent_agent
            observations, rewards, terminations, truncations, _ = ref.step(
                {c: public_action(ref, c, action[i]), o: public_action(ref, o, opponent[i])}
            )
            np.testing.assert_allclose(step.final_observation[i], observations[c], atol=1e-6)
            np.testing.assert_allclose(step.final_opponent_observation[i], observations[o], atol=1e-6)
            assert step.reward[i] == pytest.approx(rewards[c], abs=1e-6)
            assert step.opponent_reward[i] == pytest.approx(rewards[o], abs=1e-6)
            assert bool(step.terminated[i]) == terminations[c] is False
            assert bool(step.truncated[i]) == truncations[c] == (t == HORIZON - 1)
    assert step.done.all()
    assert all(not ref.agents for ref in references)


@pytest.mark.parametrize(('reference', 'batched'), PAIRS)
def test_batched_reset_draws_states_the_reference_accepts(reference, batched):
    env: BatchedParticleEnv = batched(200, seed=3)
    start = env.reset()
    state = env.get_state()
    assert np.all(np.abs(state.agent_position) <= 1.0)
    assert np.all(np.abs(state.landmark_position) <= 1.0)
    assert not state.agent_velocity.any()
    assert not state.message.any()
    assert not state.step.any()
    assert set(np.unique(state.goal)) == {0, 1, 2}
    ref = reference()
    for i in range(0, 200, 20):
        ref.set_state(state.select(slice(i, i + 1)))
        observations = {agent: ref._raw.observe(agent) for agent in ref.possible_agents}
        np.testing.assert_array_equal(start.observation[i], observations[ref.controlled_agent])
        np.testing.assert_array_equal(start.opponent_observation[i], observations[ref.opponent_agent])
        round_trip = ref.get_state()
        np.testing.assert_array_equal(round_trip.agent_position, state.agent_position[i : i + 1])
        np.testing.assert_array_equal(round_trip.goal, state.goal[i : i + 1])


def test_double_speaker_listener_goals_are_drawn_independently():
    env = BatchedDoubleSpeakerListener(3000, seed=0)
    env.reset()
    goal = env.get_state().goal
    same = float(np.mean(goal[:, 0] == goal[:, 1]))
    assert same == pytest.approx(1 / 3, abs=0.04)


@pytest.mark.parametrize(('reference', 'batched'), PAIRS)
def test_auto_reset_restarts_only_finished_copies_and_reports_their_episodes(reference, batched):
    env: BatchedParticleEnv = batched(4, seed=0)
    env.reset()
    state = env.get_state()
    state.step[:2] = HORIZON - 1
    env.set_state(state)
    sizes = env.spaces
    step = env.step(
        np.zeros((4, len(sizes.controlled_action_sizes)), dtype=np.int64),
        np.zeros((4, len(sizes.opponent_action_sizes)), dtype=np.int64),
    )
    np.testing.assert_array_equal(step.truncated, [True, True, False, False])
    np.testing.assert_array_equal(step.episode_length, [1, 1, 0, 0])
    np.testing.assert_allclose(step.episode_return[:2], step.reward[:2], rtol=1e-6)
    np.testing.assert_array_equal(step.episode_return[2:], [0.0, 0.0])
    after = env.get_state()
    np.testing.assert_array_equal(after.step, [0, 0, 1, 1])
    # Statistics restarted when the state was loaded: one step into the loaded episodes.
    np.testing.assert_array_equal(env.episode_step, [0, 0, 1, 1])
    assert not np.array_equal(after.landmark_position[:2], state.landmark_position[:2])
    np.testing.assert_array_equal(after.landmark_position[2:], state.landmark_position[2:])
    np.testing.assert_array_equal(step.final_observation[2:], step.observation[2:])


@pytest.mark.parametrize('cost', COSTS)
def test_speaker_listener_rules_as_documented(cost):
    env = BatchedSpeakerListener(1, seed=0, cost=cost)
    env.reset()
    state = env.get_state()
    listener, landmarks, goal = state.agent_position[0, 1], state.landmark_position[0], int(state.goal[0, 1])
    step = env.step(np.array([[2]]), np.array([[3]]))  # move right; say message 3
    # mpe2 integrates position with the old (zero) velocity, then sets velocity to 0.5 along +x.
    np.testing.assert_allclose(step.observation[0, :2], [0.5, 0.0])
    np.testing.assert_allclose(step.observation[0, 2:8], (landmarks - listener).ravel(), rtol=1e-6)
    np.testing.assert_array_equal(step.observation[0, 8:], [0, 0, 0, 1, 0])
    assert step.reward[0] == pytest.approx(-COSTS[cost](listener - landmarks[goal]), rel=1e-6)
    np.testing.assert_array_equal(step.opponent_observation[0], np.eye(3)[goal])


@pytest.mark.parametrize('cost', COSTS)
def test_double_speaker_listener_rules_as_documented(cost):
    env = BatchedDoubleSpeakerListener(1, seed=1, cost=cost)
    start = env.reset()
    state = env.get_state()
    position, landmarks, goal = state.agent_position[0], state.landmark_position[0], state.goal[0]
    assert start.observation.shape == (1, 18)
    assert start.opponent_observation.shape == (1, 16)
    np.testing.assert_allclose(start.observation[0, 8:10], position[1] - position[0], rtol=1e-6)
    np.testing.assert_array_equal(start.observation[0, 10:13], np.eye(3)[goal[1]])
    np.testing.assert_array_equal(start.opponent_observation[0, 8:11], np.eye(3)[goal[0]])
    step = env.step(np.array([[0, 4]]), np.array([[0, 1]]))
    np.testing.assert_array_equal(step.observation[0, 13:], np.eye(5)[1])
    np.testing.assert_array_equal(step.opponent_observation[0, 11:], np.eye(5)[4])
    costs = [COSTS[cost](position[i] - landmarks[goal[i]]) for i in range(2)]
    assert step.reward[0] == pytest.approx(-np.mean(costs), rel=1e-6)
    assert step.opponent_reward[0] == step.reward[0]


@pytest.mark.parametrize(
    ('action', 'match'),
    [
        (5, r'listener_0: action 5 is outside the action space Discrete\(5\)'),
        (-1, r'listener_0: action -1 is outside the action space Discrete\(5\)'),
        (1.0, r'listener_0: action 1.0 is outside the action space Discrete\(5\)'),
    ],
)
def test_speaker_listener_reference_rejects_bad_actions(action, match):
    env = SpeakerListener()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step({'listener_0': action, 'speaker_0': 0})


@pytest.mark.parametrize(
    ('action', 'match'),
    [
        (
            np.array([5, 0]),
            r'agent_0: action array\(\[5, 0\]\) is outside the action space MultiDiscrete\(\[5 5\]\)',
        ),
        (np.array([1]), r'agent_0: action array\(\[1\]\) has shape \(1,\); the action space MultiDiscrete'),
        (3, r'agent_0: action 3 has shape \(\); the action space MultiDiscrete\(\[5 5\]\) needs \(2,\)'),
    ],
)
def test_double_speaker_listener_reference_rejects_bad_actions(action, match):
    env = DoubleSpeakerListener()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step({'agent_0': action, 'agent_1': np.array([0, 0])})


def test_reference_rejects_a_missing_agent():
    env = SpeakerListener()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r'speaker_0: no action given'):
        env.step({'listener_0': 0})


@pytest.mark.parametrize(
    ('action', 'match'),
    [
        (np.array([[0], [5]]), r'listener_0: action 5 \(copy 1\) is outside the action space Discrete\(5\)'),
        (
            np.array([[0], [-2]]),
            r'listener_0: action -2 \(copy 1\) is outside the action space Discrete\(5\)',
        ),
        (np.array([0, 1]), r'listener_0: actions of shape \(2,\) do not fit Discrete\(5\) for 2 copies'),
        (
            np.array([[0.0], [1.0]]),
            r'listener_0: actions must be integers for Discrete\(5\), got dtype float64',
        ),
    ],
)
def test_batched_env_rejects_bad_actions_and_keeps_its_state(action, match):
    env = BatchedSpeakerListener(2, seed=0)
    env.reset()
    before = env.get_state()
    with pytest.raises(ValueError, match=match):
        env.step(action, np.zeros((2, 1), dtype=np.int64))
    np.testing.assert_array_equal(env.get_state().agent_position, before.agent_position)
    np.testing.assert_array_equal(env.get_state().step, before.step)


def test_batched_env_names_the_opponent_for_its_bad_action():
    env = BatchedDoubleSpeakerListener(1, seed=0)
    env.reset()
    with pytest.raises(
        ValueError, match=r'agent_1: action \[0, 7\] \(copy 0\) is outside .*MultiDiscrete\(\[5, 5\]\)'
    ):
        env.step(np.zeros((1, 2), dtype=np.int64), np.array([[0, 7]]))


def test_set_state_rejects_a_state_of_another_size():
    env = BatchedSpeakerListener(3, seed=0)
    env.reset()
    with pytest.raises(
        ValueError, match=r'state field agent_position has shape \(1, 2, 2\), this batch needs \(3, 2, 2\)'
    ):
        env.set_state(BatchedSpeakerListener(1, seed=0).get_state())


def test_reference_rejects_an_action_for_an_agent_not_in_play():
    env = SpeakerListener()
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match=r"ghost: not an agent of this episode \(agents are \['speaker_0', 'listener_0'\]\)"
    ):
        env.step({'listener_0': 0, 'speaker_0': 0, 'ghost': 1})


def test_an_unknown_goal_cost_is_refused():
    with pytest.raises(ValueError, match="unknown goal cost 'manhattan': use one of squared, euclidean"):
        BatchedSpeakerListener(1, cost='manhattan')
    with pytest.raises(ValueError, match="unknown goal cost 'l1'"):
        DoubleSpeakerListener(cost='l1')
