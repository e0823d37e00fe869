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
from liom_trainer.config import TrainConfig
from liom_trainer.methods import method
from liom_trainer.offline import decoder_accuracy, train_opponent_model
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


def record_bag(path: Path, model, seed: int, steps: int) -> list[Any]:
    """Roll ``model`` out in-process on speaker-listener and write what the nodes would publish."""
    config = TrainConfig(num_envs=4)
    spec = builtin_environment('speaker_listener')
    actor = ArenaActor(build_arena(config, spec, 4, seed=seed), model, method('liom'))
    actor.reset(seed=seed + 100)
    recorder = Recorder(actor)
    for _ in range(steps):
        actor.step()
    bag = BagWriter(path)
    for topic, name, _, qos in ENCODERS.values():
        bag.add_topic(f'{ARENA}/{topic}', f'liom_msgs/msg/{name}', qos())
    for stamp, batch in enumerate(recorder.messages):
        topic, _, encode, _ = ENCODERS[type(batch)]
        bag.write(f'{ARENA}/{topic}', stamp, serialize_message(encode(batch, stamp)))
    bag.close()
    return recorder.messages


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
