"""Tests of liom_trainer.offline and liom_trainer.bags: bags written, read back, trained from."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from rclpy.serialization import serialize_message
from tests.rollout_messages import ARENA, Recorder

from liom_agent_node.agent_model import save_execution_checkpoint
from liom_env_node.environments import builtin_environment
from liom_msgs_py import (
    AgentActionBatch,
    AgentObservationBatch,
    OpponentActionBatch,
    OpponentObservationBatch,
    encode_agent_action,
    encode_agent_observation,
    encode_opponent_action,
    encode_opponent_observation,
    topics,
)
from liom_trainer.bags import BagWriter, message_counts, read_messages
from liom_trainer.cli import main
from liom_trainer.config import TrainConfig
from liom_trainer.methods import method
from liom_trainer.offline import SkippedRecords, bag_chunks, decoder_accuracy, train_opponent_model
from liom_trainer.rollout import ArenaActor
from liom_trainer.training import build_arena, build_learner

ENCODERS: dict[type, tuple[str, str, Any, Any]] = {
    AgentObservationBatch: (
        topics.AGENT_OBSERVATION,
        'AgentObservation',
        encode_agent_observation,
        topics.stream_qos,
    ),
    AgentActionBatch: (topics.AGENT_ACTION, 'AgentAction', encode_agent_action, topics.answer_qos),
    OpponentObservationBatch: (
        topics.OPPONENT_OBSERVATION,
        'OpponentObservation',
        encode_opponent_observation,
        topics.stream_qos,
    ),
    OpponentActionBatch: (
        topics.OPPONENT_ACTION,
        'OpponentAction',
        encode_opponent_action,
        topics.stream_qos,
    ),
}


def rollout_messages(model, seed: int, steps: int) -> list[Any]:
    """Roll ``model`` out in-process on speaker-listener; what the nodes would publish."""
    config = TrainConfig(num_envs=4)
    spec = builtin_environment('speaker_listener')
    actor = ArenaActor(build_arena(config, spec, 4, seed=seed), model, method('liom'))
    actor.reset(seed=seed + 100)
    recorder = Recorder(actor)
    for _ in range(steps):
        actor.step()
    return recorder.messages


def write_bag(path: Path, records: list[tuple[str, bytes]]) -> None:
    """A bag of (topic relative to the arena, CDR bytes) records, stamped in order."""
    bag = BagWriter(path)
    for topic, name, _, qos in ENCODERS.values():
        bag.add_topic(f'{ARENA}/{topic}', f'liom_msgs/msg/{name}', qos())
    for stamp, (topic, raw) in enumerate(records):
        bag.write(f'{ARENA}/{topic}', stamp, raw)
    bag.close()


def encoded(batch: Any, stamp: int = 0) -> tuple[str, Any]:
    """(topic, ROS message) of a batch."""
    topic, _, encode, _ = ENCODERS[type(batch)]
    return topic, encode(batch, stamp)


def record_bag(path: Path, model, seed: int, steps: int) -> list[Any]:
    """Roll ``model`` out in-process on speaker-listener and write what the nodes would publish."""
    messages = rollout_messages(model, seed, steps)
    records = []
    for stamp, batch in enumerate(messages):
        topic, message = encoded(batch, stamp)
        records.append((topic, serialize_message(message)))
    write_bag(path, records)
    return messages


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """An agent (LIOM, untrained) and three bags of it playing the ten speakers."""
    root = tmp_path_factory.mktemp('bags')
    spec = builtin_environment('speaker_listener')
    learner = build_learner(TrainConfig(), spec, spec.spaces())
    checkpoint = root / 'agent.npz'
    save_execution_checkpoint(checkpoint, learner.model)
    bags = []
    for seed in range(3):
        record_bag(root / f'bag{seed}', learner.model, seed, steps=1000)
        bags.append(root / f'bag{seed}')
    return checkpoint, bags


def test_a_bag_reads_back_with_every_message_and_value(tmp_path):
    spec = builtin_environment('speaker_listener')
    model = build_learner(TrainConfig(), spec, spec.spaces()).model
    messages = record_bag(tmp_path / 'bag', model, seed=5, steps=60)
    counts = message_counts(tmp_path / 'bag')
    for topic, _, _, _ in ENCODERS.values():
        expected = sum(1 for m in messages if ENCODERS[type(m)][0] == topic)
        assert counts[f'{ARENA}/{topic}'] == expected, topic
    observations = [m for m in messages if isinstance(m, AgentObservationBatch)]
    read = [r.message for r in read_messages(tmp_path / 'bag', [f'{ARENA}/{topics.AGENT_OBSERVATION}'])]
    assert len(read) == len(observations)
    for original, stored in zip(observations, read, strict=True):
        np.testing.assert_array_equal(
            np.asarray(stored.observation).reshape(original.observation.shape), original.observation
        )
        np.testing.assert_array_equal(np.asarray(stored.step), original.keys.step)


def test_a_bag_is_never_overwritten(tmp_path):
    BagWriter(tmp_path / 'bag').close()
    with pytest.raises(FileExistsError, match='a bag is never overwritten'):
        BagWriter(tmp_path / 'bag')


def test_offline_training_moves_only_the_opponent_model_and_predicts_better(recorded):
    checkpoint, bags = recorded
    learner, history = train_opponent_model(checkpoint, bags[:2], bags[2], epochs=3, seed=1)
    start = history[0]
    assert start.predictions > 1000
    assert 20 in start.at_step
    # Better than the untrained decoder, and better than guessing one message for everyone
    # (the ten speakers use five messages; the untrained agent does not move the episode).
    assert history[-1].overall > start.overall + 0.2, [h.overall for h in history]
    assert history[-1].overall > 0.5
    spec = builtin_environment('speaker_listener')
    original = build_learner(TrainConfig(), spec, spec.spaces()).model  # the recorded agent's weights
    for name, value in original.policy.state_dict().items():
        torch.testing.assert_close(learner.model.policy.state_dict()[name], value, rtol=0, atol=0)
    assert decoder_accuracy(learner, bags[2]).overall == pytest.approx(history[-1].overall)


def test_offline_training_keeps_the_recorded_agents_encoder_input_scale(tmp_path, recorded):
    _, bags = recorded
    spec = builtin_environment('speaker_listener')
    scaled = build_learner(TrainConfig(encoder_input_scale=10.0), spec, spec.spaces()).model
    save_execution_checkpoint(tmp_path / 'scaled.npz', scaled)
    learner, _ = train_opponent_model(tmp_path / 'scaled.npz', bags[:1], bags[2], epochs=1)
    assert learner.model.config.encoder_input_scale == 10.0


def test_offline_training_needs_an_opponent_model(tmp_path, recorded):
    _, bags = recorded
    spec = builtin_environment('speaker_listener')
    nom = build_learner(TrainConfig(method='nom'), spec, spec.spaces()).model
    save_execution_checkpoint(tmp_path / 'nom.npz', nom)
    with pytest.raises(ValueError, match='a nom model has no opponent model to train'):
        train_opponent_model(tmp_path / 'nom.npz', bags[:1], bags[2], epochs=1)


def test_a_missing_bag_is_named_before_any_training(tmp_path, recorded):
    checkpoint, bags = recorded
    with pytest.raises(ValueError, match=f'no such bag: {tmp_path / "absent"}'):
        train_opponent_model(checkpoint, [bags[0], tmp_path / 'absent'], bags[2], epochs=1)


def _fuzzed(messages: list[Any]) -> tuple[list[tuple[str, bytes]], dict[tuple[str, str], int]]:
    """The records of ``messages`` with bad ones spliced in, and the skips expected per topic and reason."""
    records = []
    expected: dict[tuple[str, str], int] = {}

    def bad(topic: str, reason: str, raw: bytes) -> None:
        records.append((topic, raw))
        key = (f'{ARENA}/{topic}', reason)
        expected[key] = expected.get(key, 0) + 1

    for index, batch in enumerate(messages):
        topic, message = encoded(batch, index)
        records.append((topic, serialize_message(message)))
        if index % 7 == 1 and isinstance(batch, AgentActionBatch):
            bad(topic, 'undecodable', serialize_message(message)[:-5])
            short = encoded(batch, index)[1]
            short.action = short.action[:-1]
            bad(topic, 'malformed', serialize_message(short))
        if index % 11 == 0 and isinstance(batch, AgentObservationBatch):
            elsewhere = encoded(batch, index)[1]
            elsewhere.arena = '/arena_9'
            bad(topic, 'other arena', serialize_message(elsewhere))
        if index % 13 == 2 and isinstance(batch, OpponentObservationBatch):
            narrow = OpponentObservationBatch(batch.arena, batch.keys, batch.observation[:, :-1])
            bad(topic, 'does not fit', serialize_message(encoded(narrow, index)[1]))
    return records, expected


def test_offline_training_skips_bad_records_counts_them_and_learns_the_rest(tmp_path, recorded):
    checkpoint, _ = recorded
    spec = builtin_environment('speaker_listener')
    learner = build_learner(TrainConfig(), spec, spec.spaces())
    messages = rollout_messages(learner.model, seed=7, steps=120)
    records, expected = _fuzzed(messages)
    assert {reason for _, reason in expected} == {'undecodable', 'malformed', 'other arena', 'does not fit'}
    write_bag(tmp_path / 'clean', [(t, serialize_message(m)) for t, m in map(encoded, messages)])
    write_bag(tmp_path / 'fuzzed', records)

    skipped = SkippedRecords()
    clean = list(bag_chunks(tmp_path / 'clean', learner))
    fuzzed = list(bag_chunks(tmp_path / 'fuzzed', learner, skipped))
    assert skipped.counts == expected
    assert len(fuzzed) == len(clean) > 0
    for (chunk, steps), (reference, reference_steps) in zip(fuzzed, clean, strict=True):
        np.testing.assert_array_equal(steps, reference_steps)
        for name in ('observation', 'action', 'reward', 'opponent_observation', 'opponent_action'):
            torch.testing.assert_close(getattr(chunk, name), getattr(reference, name), rtol=0, atol=0)

    # Counted once per bag, not once per epoch; the training itself goes through.
    skipped = SkippedRecords()
    _, history = train_opponent_model(checkpoint, [tmp_path / 'fuzzed'], tmp_path / 'fuzzed', 2, 0, skipped)
    assert len(history) == 3
    assert skipped.counts == {key: 2 * count for key, count in expected.items()}


def test_train_from_bags_reports_what_it_skipped(tmp_path, capsys, recorded):
    checkpoint, _ = recorded
    spec = builtin_environment('speaker_listener')
    model = build_learner(TrainConfig(), spec, spec.spaces()).model
    records, expected = _fuzzed(rollout_messages(model, seed=8, steps=60))
    write_bag(tmp_path / 'fuzzed', records)
    bag = str(tmp_path / 'fuzzed')
    assert (
        main(
            [
                'train-from-bags',
                '--checkpoint',
                str(checkpoint),
                '--bags',
                bag,
                '--held-out',
                bag,
                '--epochs',
                '1',
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert f'skipped {2 * sum(expected.values())} records' in out
    for (topic, reason), count in expected.items():
        assert f'{topic}: {2 * count} {reason} (first: ' in out
    assert 'epoch 1: decoder action accuracy' in out
