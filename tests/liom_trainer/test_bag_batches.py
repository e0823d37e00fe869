"""Tests of liom_trainer.bag_batches: a bag's records as validated batches, the unusable ones counted."""

from __future__ import annotations

import dataclasses

import pytest
from rclpy.serialization import serialize_message
from tests.bag_files import TOPICS, records, rollout_batches, write_bag
from tests.rollout_messages import ARENA

from liom_msgs_py import AgentObservationBatch, topics
from liom_trainer.bag_batches import DECODERS, SkippedRecords, arena_batches, arena_streams


def test_every_valid_record_comes_back_in_order_and_every_other_is_counted_once(tmp_path):
    batches = rollout_batches('speaker_listener', 2, 10, seed=0)
    recorded = records(batches)
    tick = next(b for b in batches if isinstance(b, AgentObservationBatch))
    message = TOPICS[AgentObservationBatch][1](tick, 0)
    message.reward = message.reward[:-1]  # one reward short: valid CDR, invalid batch
    recorded.insert(3, (f'{ARENA}/{topics.AGENT_OBSERVATION}', serialize_message(message)))
    recorded.insert(5, (recorded[5][0], recorded[5][1][:-4]))  # a copy cut short: does not deserialise
    elsewhere = TOPICS[AgentObservationBatch][1](dataclasses.replace(tick, arena='/arena_7'), 0)
    recorded.insert(7, (f'{ARENA}/{topics.AGENT_OBSERVATION}', serialize_message(elsewhere)))
    bag = write_bag(tmp_path / 'bag', recorded)

    skipped = SkippedRecords()
    read = list(arena_batches(bag, skipped))
    observation = f'{ARENA}/{topics.AGENT_OBSERVATION}'
    assert skipped.counts == {
        (observation, 'malformed'): 1,
        (recorded[5][0], 'undecodable'): 1,
        (observation, 'other arena'): 1,
    }
    assert 'AgentObservation.reward has 1 values' in skipped.first_error[(observation, 'malformed')]
    assert [r.stream for r in read] == [TOPICS[type(b)][0] for b in batches]
    assert [len(r.batch) for r in read] == [len(b) for b in batches]
    assert {r.arena for r in read} == {ARENA}
    assert read[0].topic == f'{ARENA}/{read[0].stream}'
    assert [r.stamp_ns for r in read] == sorted(r.stamp_ns for r in read)


def test_streams_can_be_chosen_and_are_counted_by_arena(tmp_path):
    batches = rollout_batches('speaker_listener', 1, 6, seed=1)
    bag = write_bag(tmp_path / 'bag', records(batches), arenas=(ARENA, '/arena_1'))
    streams = arena_streams(bag)
    assert list(streams) == [ARENA, '/arena_1']
    assert streams['/arena_1'] == dict.fromkeys(DECODERS, 0)
    assert streams[ARENA][topics.AGENT_ACTION] == 6
    chosen = list(arena_batches(bag, SkippedRecords(), [topics.AGENT_ACTION]))
    assert len(chosen) == 6
    assert {r.stream for r in chosen} == {topics.AGENT_ACTION}


def test_a_topic_that_is_not_a_per_arena_liom_topic_is_refused(tmp_path):
    bag = write_bag(tmp_path / 'bag', [])
    with pytest.raises(ValueError, match=r"\['liom/model'\] are not per-arena LIOM topics"):
        list(arena_batches(bag, SkippedRecords(), ['liom/model']))
