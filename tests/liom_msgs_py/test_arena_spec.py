"""Tests of liom_msgs_py.arena_spec: the arena's announcement and the checks made against it."""

from __future__ import annotations

import dataclasses

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from liom_msgs.msg import ArenaSpec as ArenaSpecMessage
from liom_msgs_py import MessageError
from liom_msgs_py.arena_spec import ArenaSpec, decode_arena_spec, encode_arena_spec

SPEAKER_LISTENER = ArenaSpec(
    arena='/arena_0',
    env_id='a' * 32,
    started_ns=1_765_000_000_123_456_789,
    environment='speaker_listener',
    copies=10,
    observation_dim=13,
    action_sizes=(5,),
    opponent_observation_dim=3,
    opponent_action_sizes=(5,),
)


def test_a_spec_survives_the_wire_exactly():
    raw = serialize_message(encode_arena_spec(SPEAKER_LISTENER))
    assert decode_arena_spec(deserialize_message(raw, ArenaSpecMessage)) == SPEAKER_LISTENER


@pytest.mark.parametrize(
    ('changes', 'message'),
    [
        ({'env_id': ''}, 'ArenaSpec needs an env_id and an environment'),
        ({'environment': ''}, 'ArenaSpec needs an env_id and an environment'),
        ({'copies': 0}, 'has copies 0, observation width 13 and action sizes'),
        ({'action_sizes': ()}, r'action sizes \[\]; each must be positive'),
        ({'action_sizes': (5, 0)}, r'action sizes \[5, 0\]; each must be positive'),
    ],
)
def test_a_spec_that_cannot_describe_an_arena_is_refused(changes, message):
    msg = encode_arena_spec(dataclasses.replace(SPEAKER_LISTENER, **changes))
    with pytest.raises(MessageError, match=message):
        decode_arena_spec(msg)


@pytest.mark.parametrize(
    ('model', 'problem'),
    [
        (('speaker_listener', 13, (5,), None), None),
        (('speaker_listener', 13, (5,), (3, (5,))), None),
        (
            ('double_speaker_listener', 18, (5, 3), None),
            "environment 'double_speaker_listener' vs 'speaker_listener'; observation width 18 vs 13; "
            'action sizes [5, 3] vs [5]',
        ),
        (('speaker_listener', 13, (5,), (4, (5,))), 'opponent observation width 4 vs 3'),
        (('speaker_listener', 13, (5,), (3, (6,))), 'opponent action sizes [6] vs [5]'),
    ],
)
def test_a_mismatch_names_each_difference_with_both_sides(model, problem):
    environment, observation_dim, action_sizes, opponent = model
    assert SPEAKER_LISTENER.mismatch(environment, observation_dim, action_sizes, opponent) == problem


def test_the_earlier_env_keeps_the_arena_and_a_tie_goes_to_the_smaller_id():
    later = dataclasses.replace(SPEAKER_LISTENER, env_id='0' * 32, started_ns=SPEAKER_LISTENER.started_ns + 1)
    assert SPEAKER_LISTENER.precedes(later)
    assert not later.precedes(SPEAKER_LISTENER)
    tie = dataclasses.replace(SPEAKER_LISTENER, env_id='b' * 32)
    assert SPEAKER_LISTENER.precedes(tie)
    assert not tie.precedes(SPEAKER_LISTENER)


def test_a_description_names_the_environment_and_every_size():
    assert SPEAKER_LISTENER.describe() == (
        "'speaker_listener' (observation 13, actions [5], opponent observation 3, opponent actions [5])"
    )
