"""Environment specs: the built-in three, user environments by module:attribute, the PettingZoo path."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, parallel_seed_test

from liom_env_node.arena import Arena
from liom_env_node.environments import (
    BUILTIN_ENVIRONMENTS,
    EUCLIDEAN_VARIANTS,
    FORAGING_VARIANTS,
    MPE_VARIANTS,
    EnvironmentSpec,
    builtin_environment,
    load_environment,
)
from liom_env_node.example_environment import CODEBOOKS, SignalGame, signal_game
from liom_env_node.message_maps import HELD_OUT_MESSAGE_MAPS, MESSAGE_MAPS
from liom_env_node.opponents import OpponentSet
from liom_env_node.pettingzoo_vector import PettingZooVectorEnv, make_vector_env
from liom_env_node.vector import EnvironmentSpaces

EXAMPLE = 'liom_env_node.example_environment:signal_game'


@pytest.mark.parametrize(
    ('name', 'expected'),
    [
        ('speaker_listener', EnvironmentSpaces(13, 3, (5,), (5,))),
        ('double_speaker_listener', EnvironmentSpaces(18, 16, (5, 5), (5, 5))),
        ('level_based_foraging', EnvironmentSpaces(18, 18, (6,), (6,))),
    ],
)
def test_builtin_spaces_are_the_papers_and_the_batched_env_agrees(name, expected):
    spec = builtin_environment(name)
    assert spec.spaces() == expected
    assert spec.make_batched is not None
    assert spec.make_batched(2, 0).spaces == expected
    assert len(spec.make_opponents()) == 10


def test_every_builtin_environment_is_listed():
    assert {builtin_environment(name).name for name in BUILTIN_ENVIRONMENTS} == set(BUILTIN_ENVIRONMENTS)


@pytest.mark.parametrize(
    ('name', 'task'),
    [
        *((name, name.rsplit('_', 1)[0]) for name in (*EUCLIDEAN_VARIANTS, *MPE_VARIANTS)),
        *((name, 'level_based_foraging') for name in FORAGING_VARIANTS),
    ],
)
def test_variants_load_by_name_with_the_spaces_of_their_task(name, task):
    spec = builtin_environment(name)
    assert spec.name == name
    assert spec.spaces() == builtin_environment(task).spaces()


@pytest.mark.parametrize(('name', 'moved'), [('speaker_listener', 0.0), ('speaker_listener_mpe', 0.05)])
def test_the_mpe_variant_moves_the_listener_in_the_step_it_acts(name, moved):
    spec = builtin_environment(name)
    assert spec.make_batched is not None
    for env in (spec.make_batched(1, 0), make_vector_env(spec, 1, 0, batched=False)):
        first = env.reset(0).observation
        after = env.step(np.array([[2]]), np.array([[0]])).observation  # right, from rest
        # The observation holds landmark offsets: they shrink along x by what the listener moved.
        np.testing.assert_allclose(first[0, 2:8:2] - after[0, 2:8:2], moved, atol=1e-6)


def test_user_environment_loads_by_module_and_attribute():
    spec = load_environment(EXAMPLE)
    assert spec.name == 'signal_game'
    assert spec.spaces() == EnvironmentSpaces(4, 3, (3,), (3,))
    assert spec.make_batched is None
    assert load_environment('speaker_listener').name == 'speaker_listener'


@pytest.mark.parametrize(
    ('name', 'match'),
    [
        ('cart_pole', r"unknown environment 'cart_pole': built-in environments are speaker_listener, "),
        ('no_such_module_xyz:spec', r"cannot import module 'no_such_module_xyz'"),
        (
            'liom_env_node.example_environment:nothing',
            r"module 'liom_env_node.example_environment' has no attribute",
        ),
        ('liom_env_node.example_environment:CODEBOOKS', r'expected an EnvironmentSpec, got tuple'),
    ],
)
def test_bad_environment_names_are_explained(name, match):
    with pytest.raises(ValueError, match=match):
        load_environment(name)


def test_example_environment_passes_the_pettingzoo_tests():
    parallel_api_test(SignalGame(), num_cycles=30)
    parallel_seed_test(SignalGame)


def test_example_environment_rejects_bad_actions():
    env = SignalGame()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r'guesser: action 3 is outside the action space Discrete\(3\)'):
        env.step({'guesser': 3, 'signaller': 0})


def test_user_environment_runs_in_an_arena_through_the_pettingzoo_path():
    spec = load_environment(EXAMPLE)
    env = make_vector_env(spec, 6, seed=0)
    assert isinstance(env, PettingZooVectorEnv)
    arena = Arena(env, spec.make_opponents(), seed=1)
    start = arena.reset(seed=2)
    # A guesser that knows every codebook decodes the signal once it has seen one.
    inverse = np.argsort(np.asarray(CODEBOOKS), axis=1)
    observation = start.observation
    returns, opponents = [], []
    for _ in range(8 * 5):
        signal = np.argmax(observation[:, :3], axis=1)
        seen = observation[:, :3].any(axis=1)
        guess = np.where(seen, inverse[arena.opponent_id, signal], 0)
        step = arena.step(guess[:, None])
        observation = step.result.observation
        returns += list(step.result.episode_return[step.result.done])
        opponents += list(step.opponent_id[step.result.done])
    assert len(returns) == 6 * 5
    # Every step after the first is right; the first is right only when the secret is symbol 0.
    assert min(returns) >= 7.0
    assert set(opponents) == {0, 1, 2}


class TwoDimensionalObservation(SignalGame):
    """A user environment with an image-like observation."""

    def observation_space(self, agent):
        """Return a 2-D Box."""
        return spaces.Box(0.0, 1.0, shape=(2, 2))


class ContinuousAction(SignalGame):
    """A user environment with a continuous action."""

    def action_space(self, agent):
        """Return a Box."""
        return spaces.Box(-1.0, 1.0, shape=(1,))


@pytest.mark.parametrize(
    ('make', 'controlled', 'match'),
    [
        (
            TwoDimensionalObservation,
            'guesser',
            r'guesser: observation space Box.* is not supported; use a 1-D Box',
        ),
        (ContinuousAction, 'guesser', r'guesser: action space Box.* is not supported; use Discrete\(n\)'),
        (
            SignalGame,
            'listener',
            r"has agents \['guesser', 'signaller'\]; it must have exactly the controlled",
        ),
    ],
)
def test_unsupported_user_environments_are_explained(make, controlled, match):
    spec = EnvironmentSpec(
        name='bad',
        make_reference=make,
        controlled_agent=controlled,
        opponent_agent='signaller',
        make_opponents=lambda: OpponentSet([]),
    )
    with pytest.raises(ValueError, match=match):
        spec.spaces()


@pytest.mark.parametrize('name', ['speaker_listener', 'double_speaker_listener'])
def test_pettingzoo_vector_is_reproducible_and_auto_resets(name):
    spec = builtin_environment(name)
    runs = []
    for _ in range(2):
        env = PettingZooVectorEnv(spec, 3, seed=7)
        first = env.reset()
        sizes = env.spaces
        rng = np.random.default_rng(0)
        total = np.zeros(3)
        for _ in range(25):
            step = env.step(
                rng.integers(sizes.controlled_action_sizes, size=(3, len(sizes.controlled_action_sizes))),
                rng.integers(sizes.opponent_action_sizes, size=(3, len(sizes.opponent_action_sizes))),
            )
            total += step.reward
        assert step.truncated.all()
        np.testing.assert_array_equal(step.episode_length, [25, 25, 25])
        np.testing.assert_allclose(step.episode_return, total, rtol=1e-5)
        assert not np.array_equal(step.observation, step.final_observation)
        runs.append((first.observation, step.final_observation))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_pettingzoo_vector_checks_actions_like_the_batched_envs():
    env = PettingZooVectorEnv(builtin_environment('speaker_listener'), 2, seed=0)
    env.reset()
    with pytest.raises(
        ValueError, match=r'speaker_0: action 9 \(copy 0\) is outside the action space Discrete\(5\)'
    ):
        env.step(np.zeros((2, 1), dtype=np.int64), np.array([[9], [0]]))


def test_the_held_out_speakers_are_new_maps_far_from_every_training_map():
    assert HELD_OUT_MESSAGE_MAPS.shape == (10, 3)
    for row in HELD_OUT_MESSAGE_MAPS:
        assert len(set(row.tolist())) == 3  # one message per colour, as the training maps
        assert min(int((row != seen).sum()) for seen in MESSAGE_MAPS) >= 2
    assert len({tuple(row) for row in HELD_OUT_MESSAGE_MAPS.tolist()}) == 10


@pytest.mark.parametrize(
    ('opponent_set', 'expected'), [('training', 'MESSAGE_MAPS'), ('held_out', 'HELD_OUT_MESSAGE_MAPS')]
)
def test_each_opponent_set_of_speaker_listener_speaks_with_its_own_maps(opponent_set, expected):
    from liom_env_node import message_maps

    maps = getattr(message_maps, expected)
    opponents = builtin_environment('speaker_listener').opponents(opponent_set)
    colours = np.repeat(np.arange(3), 10)
    ids = np.tile(np.arange(10), 3)
    observation = np.eye(3, dtype=np.float32)[colours]
    actions, _ = opponents.act(ids, observation, opponents.initial_state(30), np.random.default_rng(0))
    np.testing.assert_array_equal(actions[:, 0], maps[ids, colours])
    assert opponents.ids == tuple(range(10))


def test_an_opponent_set_that_does_not_exist_is_refused_by_name():
    spec = builtin_environment('speaker_listener')
    with pytest.raises(
        ValueError, match="unknown opponent set 'unseen': opponent sets are training, held_out"
    ):
        spec.opponents('unseen')

    with pytest.raises(ValueError, match="environment 'signal_game' has no held-out opponent set"):
        signal_game().opponents('held_out')


def test_the_held_out_double_speaker_listener_opponents_speak_the_held_out_maps_and_navigate_anew():
    spec = builtin_environment('double_speaker_listener')
    held_out, seen = spec.opponents('held_out'), spec.opponents('training')
    assert [m.name for m in held_out.members] == [
        f'held-out-message-map-{k}+trained-navigation' for k in range(10)
    ]
    colours = np.repeat(np.arange(3), 10)
    ids = np.tile(np.arange(10), 3)
    rng = np.random.default_rng(0)
    observation = rng.normal(size=(30, 16)).astype(np.float32)
    observation[:, 8:11] = np.eye(3, dtype=np.float32)[colours]
    actions, _ = held_out.act(ids, observation, held_out.initial_state(30), np.random.default_rng(1))
    np.testing.assert_array_equal(actions[:, 1], HELD_OUT_MESSAGE_MAPS[ids, colours])
    # The navigators are other networks: on the same observations and draws they move otherwise.
    moves = [
        opponents.act(ids, observation, opponents.initial_state(30), np.random.default_rng(1))[0][:, 0]
        for opponents in (held_out, seen)
    ]
    assert (moves[0] != moves[1]).mean() > 0.2


@pytest.mark.parametrize('env', ['level_based_foraging', 'level_based_foraging_full_sight'])
def test_the_held_out_foraging_opponents_are_two_other_heuristics_and_six_new_policies(env):
    held_out = builtin_environment(env).opponents('held_out')
    assert [m.name for m in held_out.members] == ['H5', 'H6', *(f'held-out-rl-{k}' for k in range(6))]
    assert held_out.ids == tuple(range(8))
