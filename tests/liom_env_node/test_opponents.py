"""Opponent policies, opponent sets and the arena that lets them play."""

from __future__ import annotations

import numpy as np
import pytest

from liom_env_node.arena import Arena
from liom_env_node.double_speaker_listener_batched import BatchedDoubleSpeakerListener
from liom_env_node.environments import builtin_environment
from liom_env_node.message_maps import (
    MESSAGE_MAPS,
    MessageMaps,
    RandomNavigation,
    SpeakingNavigators,
    double_speaker_listener_opponents,
    speaker_listener_opponents,
)
from liom_env_node.opponents import FamilyMember, OpponentFamily, OpponentMember, OpponentPolicy, OpponentSet
from liom_env_node.speaker_listener_batched import BatchedSpeakerListener
from liom_env_node.trained_policies import TrainedPolicies

# The design document's table, rows 1..10 (message index for red, green, blue).
DESIGN_TABLE = '0 1 2 · 1 2 3 · 1 0 3 · 3 0 4 · 0 2 4 · 4 3 2 · 3 2 1 · 2 4 0 · 3 4 1 · 2 1 0'


def test_message_maps_are_the_design_table():
    rows = [[int(v) for v in row.split()] for row in DESIGN_TABLE.split(' · ')]
    np.testing.assert_array_equal(MESSAGE_MAPS, rows)
    assert not MESSAGE_MAPS.flags.writeable


@pytest.mark.parametrize('member', range(10))
def test_speaker_sends_its_message_for_every_colour(member):
    speaker = speaker_listener_opponents()[member].policy
    assert isinstance(speaker, FamilyMember)
    assert isinstance(speaker.family, MessageMaps)
    actions, _ = speaker.act(np.eye(3, dtype=np.float32), speaker.initial_state(3), np.random.default_rng())
    np.testing.assert_array_equal(actions[:, 0], MESSAGE_MAPS[member])


def test_listener_hears_the_speakers_map_one_step_later():
    env = BatchedSpeakerListener(200, seed=0)
    arena = Arena(env, OpponentSet(speaker_listener_opponents()), seed=0)
    arena.reset(seed=1)
    goal = env.get_state().goal[:, 1]
    step = arena.step(np.zeros((200, 1), dtype=np.int64))
    heard = np.argmax(step.result.observation[:, 8:], axis=1)
    np.testing.assert_array_equal(heard, MESSAGE_MAPS[step.opponent_id, goal])
    np.testing.assert_array_equal(step.opponent_action[:, 0], heard)


def test_double_speaker_listener_opponent_speaks_its_map_and_navigates_as_given():
    env = BatchedDoubleSpeakerListener(500, seed=0)
    arena = Arena(env, OpponentSet(double_speaker_listener_opponents(RandomNavigation())), seed=0)
    start = arena.reset(seed=3)
    colour = np.argmax(start.opponent_observation[:, 8:11], axis=1)
    step = arena.step(np.zeros((500, 2), dtype=np.int64))
    np.testing.assert_array_equal(step.opponent_action[:, 1], MESSAGE_MAPS[step.opponent_id, colour])
    counts = np.bincount(step.opponent_action[:, 0], minlength=5)
    assert counts.min() > 60  # uniform over 5 movements: 100 each expected
    heard = np.argmax(step.result.observation[:, 13:], axis=1)
    np.testing.assert_array_equal(heard, step.opponent_action[:, 1])


class CountingPolicy(OpponentPolicy):
    """Recurrent toy policy: its state counts the steps it has acted, and it acts with the count."""

    state_size = 1

    def act(self, observation, state, rng):
        """Return the step count (mod 5) and the incremented count."""
        return (state[:, :1].astype(np.int64) % 5), state + 1.0


class ConstantPolicy(OpponentPolicy):
    """Always the same action."""

    def __init__(self, action):
        self.action = action

    def act(self, observation, state, rng):
        """Return the constant action."""
        return np.full((observation.shape[0], 1), self.action, dtype=np.int64), state


def test_opponent_set_routes_each_copy_to_its_member_and_carries_recurrent_state():
    members = [
        OpponentMember(0, 'constant-4', 'always 4', ConstantPolicy(4)),
        OpponentMember(1, 'counter', 'counts', CountingPolicy()),
    ]
    opponents = OpponentSet(members)
    assert opponents.state_size == 1
    ids = np.array([0, 1, 1, 0])
    state = opponents.initial_state(4)
    rng = np.random.default_rng(0)
    observation = np.zeros((4, 3), dtype=np.float32)
    seen = []
    for _ in range(3):
        actions, state = opponents.act(ids, observation, state, rng)
        seen.append(actions[:, 0].tolist())
    assert seen == [[4, 0, 0, 4], [4, 1, 1, 4], [4, 2, 2, 4]]
    np.testing.assert_array_equal(state[:, 0], [0.0, 3.0, 3.0, 0.0])


def test_opponent_set_serves_a_family_in_one_call_and_other_members_alone():
    calls = []

    class RecordingMaps(MessageMaps):
        """Message maps that record how many copies each call served."""

        def act_as(self, variant, observation, state, rng):
            """Record, then act as the maps."""
            calls.append(('family', variant.tolist()))
            return super().act_as(variant, observation, state, rng)

    maps = RecordingMaps()
    members = [OpponentMember(k, f'map-{k}', '', maps.member(k)) for k in range(3)]
    members.append(OpponentMember(3, 'constant-4', '', ConstantPolicy(4)))
    opponents = OpponentSet(members)
    ids = np.array([2, 0, 3, 2, 1])
    colours = np.eye(3, dtype=np.float32)[[0, 1, 2, 2, 0]]
    actions, _ = opponents.act(ids, colours, opponents.initial_state(5), np.random.default_rng())
    np.testing.assert_array_equal(
        actions[:, 0], [MESSAGE_MAPS[2, 0], MESSAGE_MAPS[0, 1], 4, MESSAGE_MAPS[2, 2], 1]
    )
    # One call for the three maps (rows 0, 1, 3, 4 with their own variants); the constant acts alone.
    assert calls == [('family', [2, 0, 2, 1])]


def test_opponent_set_rejects_unknown_ids_when_acting():
    opponents = OpponentSet(speaker_listener_opponents())
    with pytest.raises(ValueError, match=r'opponent id 12 does not exist: ids are 0..9'):
        opponents.act(
            np.array([0, 12]),
            np.eye(3, dtype=np.float32)[:2],
            opponents.initial_state(2),
            np.random.default_rng(),
        )


def test_arena_resets_recurrent_opponent_state_at_each_episode_start():
    members = [OpponentMember(0, 'counter', 'counts', CountingPolicy())]
    env = BatchedSpeakerListener(2, seed=0)
    arena = Arena(env, OpponentSet(members), seed=0)
    arena.reset(seed=0)
    actions = [arena.step(np.zeros((2, 1), dtype=np.int64)).opponent_action[0, 0] for _ in range(30)]
    # 25 steps per episode: the count restarts at the second episode's first step.
    assert actions[:6] == [0, 1, 2, 3, 4, 0]
    assert actions[24] == 24 % 5
    assert actions[25] == 0


def test_arena_draws_one_selected_opponent_per_episode():
    env = BatchedSpeakerListener(40, seed=0)
    arena = Arena(env, OpponentSet(speaker_listener_opponents()), opponent_ids=[2, 5, 7], seed=4)
    arena.reset(seed=4)
    per_episode: dict[tuple[int, int], set[int]] = {}
    for _ in range(25 * 6):
        step = arena.step(np.zeros((40, 1), dtype=np.int64))
        for copy in range(40):
            per_episode.setdefault((copy, int(step.episode[copy])), set()).add(int(step.opponent_id[copy]))
    assert all(len(ids) == 1 for ids in per_episode.values())
    drawn = [next(iter(ids)) for ids in per_episode.values()]
    assert set(drawn) == {2, 5, 7}
    assert len(per_episode) == 40 * 6
    assert arena.episode.tolist() == [6] * 40


def test_arena_reset_copies_starts_the_next_episode_of_those_copies_only():
    env = BatchedSpeakerListener(3, seed=0)
    arena = Arena(env, OpponentSet(speaker_listener_opponents()), seed=0)
    arena.reset(seed=0)
    arena.step(np.zeros((3, 1), dtype=np.int64))
    arena.reset_copies(np.array([False, True, False]))
    assert arena.episode.tolist() == [0, 1, 0]
    np.testing.assert_array_equal(env.get_state().step, [1, 0, 1])


def test_arena_must_be_reset_before_stepping():
    arena = Arena(BatchedSpeakerListener(1), OpponentSet(speaker_listener_opponents()))
    with pytest.raises(RuntimeError, match='reset the arena before stepping it'):
        arena.step(np.zeros((1, 1), dtype=np.int64))


@pytest.mark.parametrize(
    ('ids', 'match'),
    [
        ([], 'select at least one opponent id'),
        ([10], r'opponent id 10 does not exist: ids are 0..9'),
        ([-1], r'opponent id -1 does not exist'),
    ],
)
def test_bad_opponent_selections_are_explained(ids, match):
    opponents = builtin_environment('level_based_foraging').make_opponents()
    with pytest.raises(ValueError, match=match):
        opponents.check_ids(ids)


def test_registry_names_ten_opponents_per_environment():
    for name in ('speaker_listener', 'double_speaker_listener', 'level_based_foraging'):
        opponents = builtin_environment(name).make_opponents()
        assert [m.id for m in opponents.members] == list(range(10))
        assert len({m.name for m in opponents.members}) == 10
        assert opponents.ids == tuple(range(10))
    foraging = builtin_environment('level_based_foraging').make_opponents()
    trained = [m.policy for m in foraging.members[4:]]
    assert all(isinstance(p, FamilyMember) and isinstance(p.family, TrainedPolicies) for p in trained)
    navigator = double_speaker_listener_opponents()[0].policy
    assert isinstance(navigator, FamilyMember)
    assert isinstance(navigator.family, SpeakingNavigators)
    assert isinstance(navigator.family.navigation, TrainedPolicies)


class MemberMovement(OpponentFamily):
    """Member k always moves k % 5."""

    def act_as(self, variant, observation, state, rng):
        """Move k % 5."""
        return (variant % 5)[:, None], state


def test_speaking_navigators_route_rows_to_each_members_navigation():
    maps = MessageMaps(colour=slice(8, 11))
    family = SpeakingNavigators(maps, MemberMovement())
    observation = np.zeros((4, 16), dtype=np.float32)
    observation[:, 8:11] = np.eye(3, dtype=np.float32)[[0, 1, 2, 0]]
    variant = np.array([3, 7, 3, 9])
    actions, _ = family.act_as(variant, observation, family.initial_state(4), np.random.default_rng())
    np.testing.assert_array_equal(actions[:, 0], [3, 2, 3, 4])
    np.testing.assert_array_equal(actions[:, 1], MESSAGE_MAPS[variant, [0, 1, 2, 0]])


def test_opponent_set_ids_must_count_from_zero():
    with pytest.raises(ValueError, match=r'opponent ids must be 0..1 in order, got \[1, 0\]'):
        OpponentSet(
            [OpponentMember(1, 'a', '', ConstantPolicy(0)), OpponentMember(0, 'b', '', ConstantPolicy(0))]
        )
