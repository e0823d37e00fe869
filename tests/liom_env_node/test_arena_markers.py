"""The arena view: markers decoded from their wire form show the environment's state at that step.

Positions are checked against the agents' own observations where those show them (landmark
offsets, the message heard, the goal colour the speaker sees), so a marker drawn from the wrong
copy, agent or step fails.
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from liom_env_node.arena import Arena
from liom_env_node.arena_markers import (
    CELL,
    CONTROLLED_RGBA,
    FOOD_RGBA,
    OPPONENT_RGBA,
    arena_markers,
)
from liom_env_node.double_speaker_listener_batched import BatchedDoubleSpeakerListener
from liom_env_node.environments import builtin_environment
from liom_env_node.foraging import FIELD_SIZE, ForagingState
from liom_env_node.foraging_batched import BatchedLevelBasedForaging
from liom_env_node.markers import FRAME_ID
from liom_env_node.pettingzoo_vector import make_vector_env
from liom_env_node.speaker_listener_batched import BatchedSpeakerListener
from liom_env_node.vector import BatchedEnv

COPIES = 3
SHOWN = 2
LOAD = 5
ENVIRONMENTS: dict[type[BatchedEnv], str] = {
    BatchedSpeakerListener: 'speaker_listener',
    BatchedDoubleSpeakerListener: 'double_speaker_listener',
    BatchedLevelBasedForaging: 'level_based_foraging',
}


def decode(array: MarkerArray) -> dict[tuple[str, int], Marker]:
    """The markers as a viewer receives them, by (namespace, id), after the leading DELETEALL."""
    received = deserialize_message(serialize_message(array), MarkerArray)
    first, *rest = received.markers
    assert first.action == Marker.DELETEALL
    by_key = {(m.ns, m.id): m for m in rest}
    assert len(by_key) == len(rest), 'a (namespace, id) pair used twice'
    assert all(m.header.frame_id == FRAME_ID and m.action == Marker.ADD for m in rest)
    return by_key


def xy(marker: Marker) -> np.ndarray:
    return np.array([marker.pose.position.x, marker.pose.position.y])


def rgba(marker: Marker) -> tuple[float, ...]:
    c = marker.color
    return (c.r, c.g, c.b, c.a)


def played_arena(env: BatchedEnv, steps: int, seed: int = 5) -> tuple[Arena, np.ndarray, np.ndarray]:
    """An arena over ``env`` after ``steps`` random steps; the last observations of both agents."""
    spec = builtin_environment(ENVIRONMENTS[type(env)])
    arena = Arena(env, spec.make_opponents(), None, seed)
    start = arena.reset(seed)
    observation, opponent_observation = start.observation, start.opponent_observation
    rng = np.random.default_rng(seed)
    sizes = np.array(env.spaces.controlled_action_sizes)
    for _ in range(steps):
        result = arena.step(rng.integers(0, sizes, size=(COPIES, sizes.size))).result
        observation, opponent_observation = result.observation, result.opponent_observation
    return arena, observation, opponent_observation


@pytest.mark.parametrize('steps', [0, 7])
def test_speaker_listener_markers_show_the_copy_as_the_listener_and_speaker_observe_it(steps):
    env = BatchedSpeakerListener(COPIES, seed=5)
    arena, observation, speaker_view = played_arena(env, steps)
    markers = decode(arena_markers(arena, SHOWN, stamp_ns=12_000_000_123, show_opponent=True))
    seen = observation[SHOWN]
    state = env.get_state()
    listener, speaker = markers[('agents', 1)], markers[('agents', 0)]
    assert rgba(listener) == pytest.approx(CONTROLLED_RGBA)
    assert rgba(speaker) == pytest.approx(OPPONENT_RGBA)
    np.testing.assert_allclose(xy(listener), state.agent_position[SHOWN, 1])
    for k in range(3):  # the listener sees each landmark's offset from itself
        np.testing.assert_allclose(
            xy(markers[('landmarks', k)]) - xy(listener), seen[2 + 2 * k : 4 + 2 * k], atol=1e-6
        )
    # The goal line runs from the listener to the landmark of the colour the speaker sees.
    goal = int(np.argmax(speaker_view[SHOWN]))
    line = markers[('goals', 1)]
    ends = np.array([[p.x, p.y] for p in line.points])
    np.testing.assert_allclose(ends, [xy(listener), xy(markers[('landmarks', goal)])])
    assert rgba(line) == pytest.approx(rgba(markers[('landmarks', goal)]))
    assert ('goals', 0) not in markers  # the speaker does not move
    heard = seen[8:13]
    expected = f'says {int(np.argmax(heard))}' if heard.any() else 'silent'
    assert markers[('messages', 0)].text == expected
    assert ('messages', 1) not in markers  # the listener does not speak
    assert markers[('labels', 1)].text == 'listener_0 (controlled)'
    caption = markers[('caption', 0)].text
    assert f'step {steps}' in caption
    assert f'copy {SHOWN}' in caption
    assert f'opponent {int(arena.opponent_id[SHOWN])}' in caption
    assert listener.header.stamp.sec == 12
    assert listener.header.stamp.nanosec == 123


def test_double_speaker_listener_markers_show_both_goals_and_both_messages():
    arena, observation, opponent_view = played_arena(BatchedDoubleSpeakerListener(COPIES, seed=5), 9)
    markers = decode(arena_markers(arena, SHOWN, stamp_ns=1, show_opponent=False))
    mine, theirs = observation[SHOWN], opponent_view[SHOWN]
    controlled, opponent = markers[('agents', 0)], markers[('agents', 1)]
    assert rgba(controlled) == pytest.approx(CONTROLLED_RGBA)
    for k in range(3):
        np.testing.assert_allclose(
            xy(markers[('landmarks', k)]) - xy(controlled), mine[2 + 2 * k : 4 + 2 * k], atol=1e-6
        )
    np.testing.assert_allclose(xy(opponent) - xy(controlled), mine[8:10], atol=1e-6)
    # Each agent sees the colour of the other's goal.
    for agent, goal_seen_by_other in ((0, theirs[8:11]), (1, mine[10:13])):
        goal = int(np.argmax(goal_seen_by_other))
        end = markers[('goals', agent)].points[1]
        np.testing.assert_allclose([end.x, end.y], xy(markers[('landmarks', goal)]))
    # And hears the other's message.
    for agent, heard in ((0, theirs[11:16]), (1, mine[13:18])):
        assert heard.any()
        assert markers[('messages', agent)].text == f'says {int(np.argmax(heard))}'
    assert 'opponent' not in markers[('caption', 0)].text


def foraging_state(copies: int) -> ForagingState:
    """Every copy: agent_0 (level 2) next to a level-1 food it can load alone; two more foods."""
    food_position = np.tile([[5, 6], [12, 3], [16, 16], [-1, -1]], (copies, 1, 1))
    food_level = np.tile([1, 3, 2, 0], (copies, 1))
    return ForagingState(
        player_position=np.tile([[5, 5], [14, 9]], (copies, 1, 1)),
        player_level=np.tile([2, 1], (copies, 1)),
        food_position=food_position,
        food_level=food_level,
        food_spawned=np.full(copies, 6),
        step=np.full(copies, 11),
    )


def test_foraging_markers_show_the_field_after_a_food_is_collected():
    env = BatchedLevelBasedForaging(COPIES, seed=5)
    arena, _, _ = played_arena(env, 0)
    env.set_state(foraging_state(COPIES))
    result = arena.step(np.full((COPIES, 1), LOAD)).result
    state = env.get_state()
    assert result.reward[SHOWN] > 0  # the food at (5, 6) was collected
    markers = decode(arena_markers(arena, SHOWN, stamp_ns=0, show_opponent=True))
    present = np.flatnonzero(state.food_level[SHOWN] > 0)
    assert present.size == 2
    assert sorted(key[1] for key in markers if key[0] == 'foods') == present.tolist()
    for slot in present:
        row, col = state.food_position[SHOWN, slot]
        food = markers[('foods', int(slot))]
        # Row 0 at the top, column 0 at the left, the field centred on the origin.
        np.testing.assert_allclose(xy(food), [-1 + (col + 0.5) * CELL, 1 - (row + 0.5) * CELL])
        assert rgba(food) == pytest.approx(FOOD_RGBA)
        assert markers[('food_levels', int(slot))].text == str(state.food_level[SHOWN, slot])
    for player in (0, 1):
        row, col = state.player_position[SHOWN, player]
        agent = markers[('agents', player)]
        np.testing.assert_allclose(xy(agent), [-1 + (col + 0.5) * CELL, 1 - (row + 0.5) * CELL])
        assert markers[('agent_levels', player)].text == str(state.player_level[SHOWN, player])
    assert rgba(markers[('agents', 0)]) == pytest.approx(CONTROLLED_RGBA)
    assert len(markers[('grid', 0)].points) == 4 * (FIELD_SIZE + 1)
    # The step of the keys on the topics (loading a state restarts the episode's count).
    assert f'step {int(env.episode_step[SHOWN])} ' in markers[('caption', 0)].text


def test_the_sight_window_holds_exactly_the_foods_the_controlled_agent_observes():
    env = BatchedLevelBasedForaging(COPIES, seed=5)
    arena, _, _ = played_arena(env, 0)
    env.set_state(foraging_state(COPIES))
    observation = arena.step(np.zeros((COPIES, 1), np.int64)).result.observation
    markers = decode(arena_markers(arena, SHOWN, stamp_ns=0, show_opponent=True))
    corners = np.array([[p.x, p.y] for p in markers[('sight', 0)].points])
    low, high = corners.min(axis=0), corners.max(axis=0)
    foods = {slot: xy(food) for (namespace, slot), food in markers.items() if namespace == 'foods'}
    inside = [slot for slot, centre in foods.items() if np.all(centre > low) and np.all(centre < high)]
    shown_levels = sorted(int(markers[('food_levels', slot)].text) for slot in inside)
    observed_levels = sorted(int(level) for level in observation[SHOWN, 2:12:3] if level > 0)
    assert shown_levels == observed_levels
    assert 0 < len(inside) < len(foods)


def test_an_environment_without_a_view_and_a_missing_copy_are_named():
    spec = builtin_environment('speaker_listener')
    arena = Arena(make_vector_env(spec, 2, 0, batched=False), spec.make_opponents(), None, 0)
    arena.reset(0)
    with pytest.raises(ValueError, match='PettingZooVectorEnv has no arena view'):
        arena_markers(arena, 0, 0, show_opponent=True)
    batched, _, _ = played_arena(BatchedSpeakerListener(COPIES, seed=5), 0)
    with pytest.raises(ValueError, match=r'copy 3 is not in the arena \(copies 0 to 2\)'):
        arena_markers(batched, 3, 0, show_opponent=True)
