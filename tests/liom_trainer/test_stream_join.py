"""Tests of liom_trainer.stream_join: chunks from keyed messages equal the in-process rollout's."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
from numpy.typing import NDArray
from tests.rollout_messages import Recorder, keys

from liom_env_node.environments import builtin_environment
from liom_msgs_py import (
    AgentActionBatch,
    AgentObservationBatch,
    OpponentActionBatch,
    OpponentObservationBatch,
)
from liom_trainer.config import TrainConfig
from liom_trainer.learner import Chunk
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.stream_join import ArenaStream
from liom_trainer.training import build_arena, build_learner

ARENA = '/arena_0'


def feed(stream: ArenaStream, message: Any) -> None:
    adders: dict[type, Any] = {
        AgentObservationBatch: stream.add_observation,
        AgentActionBatch: stream.add_action,
        OpponentObservationBatch: stream.add_opponent_observation,
        OpponentActionBatch: stream.add_opponent_action,
    }
    adders[type(message)](message)


def assert_chunks_equal(ours: Chunk, theirs: Chunk, privileged: bool) -> None:
    """Equal wherever the learner reads them.

    The one difference allowed: after an episode that ended with the chunk's last step, the
    in-process chunk's bootstrap row holds the next episode's first observation and the joined
    chunk the episode's last one; the learner masks that row's value (done), so it never counts.
    """
    ended = theirs.done[-1]
    for name in (
        'encoder_input',
        'observation',
        'episode_start',
        'action',
        'reward',
        'done',
        'truncation_value',
        'truncated',
        'opponent_observation',
        'opponent_action',
    ):
        if name.startswith('opponent') and not privileged:
            assert getattr(ours, name).shape[-1] == 0, name  # a model without decoder gets no targets
            continue
        left, right = getattr(ours, name), getattr(theirs, name)
        if left is None or right is None:
            assert left is right, name
            continue
        assert left.shape == right.shape, name
        if left.shape[0] == theirs.done.shape[0] + 1:  # has the bootstrap row
            torch.testing.assert_close(left[-1][~ended], right[-1][~ended], rtol=1e-5, atol=1e-5, msg=name)
            left, right = left[:-1], right[:-1]
        torch.testing.assert_close(left, right, rtol=1e-5, atol=1e-5, msg=name)
    if theirs.initial_state is None:
        assert ours.initial_state is None
    else:
        assert ours.initial_state is not None
        torch.testing.assert_close(
            ours.initial_state.hidden, theirs.initial_state.hidden, rtol=1e-5, atol=1e-5
        )
        torch.testing.assert_close(ours.initial_state.cell, theirs.initial_state.cell, rtol=1e-5, atol=1e-5)


def assert_same_loss(learner, ours: Chunk, theirs: Chunk) -> None:
    steps, copies = theirs.action.shape[:2]
    noise = learner.draw_noise(steps * copies)
    total, metrics = learner.loss(ours, noise)
    expected_total, expected_metrics = learner.loss(theirs, noise)
    torch.testing.assert_close(total, expected_total, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(metrics, expected_metrics, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ('env', 'name', 'shuffle'),
    [
        ('speaker_listener', 'liom', False),
        ('speaker_listener', 'liom', True),
        ('level_based_foraging', 'liom', True),
        ('double_speaker_listener', 'nom', True),
    ],
)
def test_chunks_joined_from_messages_equal_the_in_process_rollout(env: str, name: str, shuffle: bool) -> None:
    config = TrainConfig(
        env=env, method=name, num_envs=3, bootstrap_truncated=True, return_normalization=False
    )
    spec = builtin_environment(env)
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(
        build_arena(config, spec, 3, seed=1), learner.model, method(name), bootstrap_truncated=True
    )
    actor.reset(seed=2)
    recorder = Recorder(actor)
    collector = RolloutCollector(actor, config.rollout_length)
    expected = [collector.collect() for _ in range(24)]  # 120 steps: several episode ends
    actor.step()  # the tick after the last one is answered: it settles the last transition
    messages = recorder.messages
    if shuffle:  # the streams are separate topics: only the order within one topic is kept
        rng = np.random.default_rng(0)
        by_topic: dict[type, list[Any]] = {}
        for message in messages:
            by_topic.setdefault(type(message), []).append(message)
        queues = list(by_topic.values())
        messages = []
        while any(queues):
            queue = queues[int(rng.integers(len(queues)))]
            if queue:
                messages.append(queue.pop(0))
    stream = ArenaStream(
        learner.model, config.rollout_length, bootstrap_truncated=True, privileged=name == 'liom'
    )
    chunks = []
    for message in messages:
        feed(stream, message)
        while stream.ready():
            chunks.append(stream.chunk())
    assert len(chunks) == len(expected)
    for ours, theirs in zip(chunks, expected, strict=True):
        assert_chunks_equal(ours, theirs, privileged=name == 'liom')
        assert_same_loss(learner, ours, theirs)
    assert stream.finished_returns, 'no episode ended'


def _two_answered_steps_and_the_third_tick(stream: ArenaStream, episode: int) -> NDArray[np.float32]:
    """Steps 0 and 1 of ``episode`` answered, tick 2 published (rewards r_t = -(t + 1))."""
    observations = np.random.default_rng(episode).normal(size=(3, 13)).astype(np.float32)
    no = np.zeros(1, np.bool_)
    for t in range(3):
        stream.add_observation(
            AgentObservationBatch(
                ARENA, keys([0], [episode], [t]), observations[t : t + 1], np.full(1, -t, np.float32), no, no
            )
        )
        if t < 2:
            stream.add_action(AgentActionBatch(ARENA, keys([0], [episode], [t]), np.array([[t]], np.int32)))
    return observations


def _timeout_at_step_2(stream: ArenaStream, observations: NDArray[np.float32], episode: int) -> None:
    """The lockstep timeout at step 2: the env publishes o_2 again as the cut episode's final one."""
    stream.add_observation(
        AgentObservationBatch(
            ARENA,
            keys([0], [episode], [2]),
            observations[2:3],
            np.zeros(1, np.float32),
            np.zeros(1, np.bool_),
            np.ones(1, np.bool_),
        )
    )


def _nom_stream(steps: int) -> ArenaStream:
    config = TrainConfig(env='speaker_listener', method='nom', num_envs=1)
    spec = builtin_environment('speaker_listener')
    learner = build_learner(config, spec, spec.spaces())
    return ArenaStream(learner.model, steps=steps, bootstrap_truncated=True, privileged=False)


def test_a_chunk_needs_the_next_tick_but_not_its_answer() -> None:
    stream = _nom_stream(steps=2)
    observations = np.random.default_rng(0).normal(size=(3, 13)).astype(np.float32)
    no = np.zeros(1, np.bool_)
    for t in range(3):
        if t == 2:
            assert not stream.ready()  # step 1's reward and next observation come with tick 2
        stream.add_observation(
            AgentObservationBatch(
                ARENA, keys([0], [0], [t]), observations[t : t + 1], np.full(1, -t, np.float32), no, no
            )
        )
        if t < 2:
            stream.add_action(AgentActionBatch(ARENA, keys([0], [0], [t]), np.array([[t]], np.int32)))
    assert stream.ready()  # an agent holding tick 2 for a newer model does not block this chunk
    chunk = stream.chunk()
    assert chunk.done[:, 0].tolist() == [False, False]
    assert chunk.reward[:, 0].tolist() == [-1.0, -2.0]
    torch.testing.assert_close(chunk.observation[2, 0], torch.from_numpy(observations[2]))


def test_a_timeout_ends_the_episode_at_the_unanswered_step() -> None:
    stream = _nom_stream(steps=2)
    observations = _two_answered_steps_and_the_third_tick(stream, 0)
    _timeout_at_step_2(stream, observations, 0)
    chunk = stream.chunk()
    assert chunk.done[:, 0].tolist() == [False, True]
    assert chunk.reward[:, 0].tolist() == [-1.0, -2.0]
    assert chunk.truncation_value[1, 0] != 0.0  # bootstrapped from V(o_2)
    torch.testing.assert_close(chunk.observation[2, 0], torch.from_numpy(observations[2]))
    assert stream.finished_returns == [-3.0]
    assert stream.pending == 0


def test_a_timeout_after_the_chunk_was_cut_closes_the_episode_and_the_next_starts_afresh() -> None:
    stream = _nom_stream(steps=2)
    observations = _two_answered_steps_and_the_third_tick(stream, 0)
    first = stream.chunk()  # cut before the timeout: its last step is bootstrapped from V(o_2)
    assert first.done[:, 0].tolist() == [False, False]
    torch.testing.assert_close(first.observation[2, 0], torch.from_numpy(observations[2]))
    _timeout_at_step_2(stream, observations, 0)
    assert stream.finished_returns == [-3.0]
    assert stream.pending == 0
    _two_answered_steps_and_the_third_tick(stream, 1)
    second = stream.chunk()
    assert second.episode_start[:, 0].tolist() == [True, False, False]
    assert stream.finished_returns == [-3.0]  # episode 1 goes on


def test_a_new_env_closes_the_old_ones_episodes_and_its_own_start_afresh() -> None:
    stream = _nom_stream(steps=3)
    _two_answered_steps_and_the_third_tick(stream, 0)
    stream.add_action(AgentActionBatch(ARENA, keys([0], [0], [2]), np.array([[2]], np.int32)))
    assert not stream.ready()  # the env was killed before tick 3: step 2 never completes
    assert stream.restart() == 1  # step 2, answered, whose next tick never came
    assert stream.pending == 0
    assert stream.finished_returns == [-3.0]
    _two_answered_steps_and_the_third_tick(stream, 0)  # the new env numbers from episode 0 again
    chunk = stream.chunk()
    assert chunk.done[:, 0].tolist() == [False, True, False]  # the old episode cut where it stopped
    assert chunk.truncated[:, 0].tolist() == [False, True, False]
    assert chunk.episode_start[:, 0].tolist() == [True, False, True, False]
    assert chunk.reward[:, 0].tolist() == [-1.0, -2.0, -1.0]


def test_a_timeout_at_the_first_step_leaves_nothing_pending() -> None:
    stream = _nom_stream(steps=2)
    observations = np.random.default_rng(0).normal(size=(1, 13)).astype(np.float32)
    no, yes = np.zeros(1, np.bool_), np.ones(1, np.bool_)
    for truncated in (no, yes):
        stream.add_observation(
            AgentObservationBatch(
                ARENA, keys([0], [0], [0]), observations[:1], np.zeros(1, np.float32), no, truncated
            )
        )
    assert stream.pending == 0
    assert not stream.ready()


@pytest.mark.parametrize(
    ('batch', 'message'),
    [
        (
            OpponentObservationBatch(ARENA, keys([0], [0], [0]), np.zeros((1, 2), np.float32)),
            'opponent observation rows have 2 values, this model needs 3',
        ),
        (
            OpponentActionBatch(ARENA, keys([0], [0], [0]), np.zeros((1, 2), np.int32)),
            'opponent action rows have 2 values, this model needs 1',
        ),
    ],
)
def test_opponent_messages_of_another_width_are_refused_before_they_enter_the_join(
    batch: Any, message: str
) -> None:
    spec = builtin_environment('speaker_listener')
    learner = build_learner(TrainConfig(env='speaker_listener', num_envs=1), spec, spec.spaces())
    assert learner.opponent_widths == (3, 1)
    stream = ArenaStream(learner.model, 5, True, True, learner.opponent_widths)
    add = (
        stream.add_opponent_observation
        if isinstance(batch, OpponentObservationBatch)
        else stream.add_opponent_action
    )
    with pytest.raises(ValueError, match=message):
        add(batch)
    assert stream.pending == 0
