"""Tests of liom_trainer.bag_steps: every row holds what the bag holds at its key, nothing else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.bag_files import LATENT, bag_values, records, rollout_batches, write_bag
from tests.rollout_messages import ARENA

from liom_msgs_py import OpponentActionBatch, OpponentEpisodeBatch, OpponentObservationBatch
from liom_trainer.bag_batches import SkippedRecords
from liom_trainer.bag_steps import read_bag_steps


@pytest.mark.parametrize(('environment', 'steps'), [('speaker_listener', 60), ('level_based_foraging', 120)])
def test_each_row_holds_the_values_the_bag_has_at_its_key(tmp_path, environment, steps):
    bag = write_bag(tmp_path / 'bag', records(rollout_batches(environment, copies=3, steps=steps, seed=2)))
    values = bag_values(bag)
    rows = read_bag_steps(bag)
    keys = list(
        zip(rows.arena.tolist(), rows.copy.tolist(), rows.episode.tolist(), rows.step.tolist(), strict=True)
    )
    assert keys == values.steps()  # sorted, one per answered step whose next observation is in
    assert len(keys) == 3 * steps - 3  # every copy's last answered tick waits for its successor
    assert rows.unjoined == {ARENA: 3}
    ended = 0
    for row, key in enumerate(keys):
        successor = (*key[:3], key[3] + 1)
        observation, _ = values.tick[key]
        np.testing.assert_array_equal(rows.observation[row], observation)
        np.testing.assert_array_equal(rows.action[row], values.action[key])
        assert rows.model_version[row] == values.model_version[key]
        if successor in values.final:
            last, reward, terminated, truncated = values.final[successor]
            ended += 1
        else:
            (last, reward), terminated, truncated = values.tick[successor], False, False
        np.testing.assert_array_equal(rows.next_observation[row], last)
        assert rows.reward[row] == np.float32(reward)
        assert (rows.terminated[row], rows.truncated[row]) == (terminated, truncated)
        mean, log_var = values.embedding[key]
        np.testing.assert_array_equal(rows.embedding_mean[row], mean)
        np.testing.assert_array_equal(rows.embedding_log_var[row], log_var)
        np.testing.assert_array_equal(rows.opponent_observation[row], values.opponent_observation[key])
        np.testing.assert_array_equal(rows.opponent_action[row], values.opponent_action[key])
        assert (rows.opponent_set[row], rows.opponent_id[row]) == values.opponent[key[:3]]
    assert ended > 0, 'no episode ended in the recording'
    assert rows.has_embedding.all()
    assert rows.has_opponent.all()
    assert rows.has_opponent_id.all()
    assert rows.embedding_mean.shape[1] == LATENT


def test_without_the_privileged_topics_rows_join_without_the_opponent(tmp_path):
    batches = rollout_batches('speaker_listener', copies=2, steps=30, seed=0)
    private = (OpponentObservationBatch, OpponentActionBatch, OpponentEpisodeBatch)
    full = read_bag_steps(write_bag(tmp_path / 'full', records(batches)))
    local = read_bag_steps(
        write_bag(tmp_path / 'local', records([b for b in batches if not isinstance(b, private)]))
    )
    assert len(local) == len(full) > 0
    np.testing.assert_array_equal(local.observation, full.observation)
    np.testing.assert_array_equal(local.action, full.action)
    assert local.opponent_observation.shape == (len(local), 0)
    assert not local.has_opponent.any()
    assert not local.has_opponent_id.any()
    assert local.has_embedding.all()


def test_a_record_that_does_not_fit_its_stream_is_skipped_and_its_keys_are_missing(tmp_path):
    batches = rollout_batches('speaker_listener', copies=2, steps=20, seed=1)
    index = next(i for i, b in enumerate(batches) if isinstance(b, OpponentObservationBatch) and i > 20)
    narrow = batches[index]
    batches[index] = dataclasses.replace(narrow, observation=narrow.observation[:, :-1])
    skipped = SkippedRecords()
    rows = read_bag_steps(write_bag(tmp_path / 'bag', records(batches)), skipped)
    assert skipped.counts == {(f'{ARENA}/opponent/observation', 'does not fit'): 1}
    assert 'opponent observation rows have 2 values, earlier messages had 3' in skipped.lines()[0]
    lost = set(
        zip(narrow.keys.copy.tolist(), narrow.keys.episode.tolist(), narrow.keys.step.tolist(), strict=True)
    )
    kept = set(zip(rows.copy.tolist(), rows.episode.tolist(), rows.step.tolist(), strict=True))
    assert not lost & kept
    assert len(rows) == 2 * 20 - 2 - len(lost)


def test_arenas_are_chosen_by_name_and_a_missing_one_is_named(tmp_path):
    first = rollout_batches('speaker_listener', copies=2, steps=12, seed=0)
    second = [dataclasses.replace(b, arena='/arena_1') for b in rollout_batches('speaker_listener', 1, 12, 3)]
    bag = write_bag(tmp_path / 'bag', records(first + second), arenas=(ARENA, '/arena_1'))
    both = read_bag_steps(bag)
    assert sorted(set(both.arena.tolist())) == [ARENA, '/arena_1']
    only = read_bag_steps(bag, arenas=['/arena_1'])
    assert set(only.arena.tolist()) == {'/arena_1'}
    assert len(only) == 11
    assert len(both) == 11 + 2 * 11
    with pytest.raises(ValueError, match='holds no arena /arena_9 \\(it holds: /arena_0, /arena_1\\)'):
        read_bag_steps(bag, arenas=['/arena_9'])


def test_arenas_of_different_widths_cannot_share_one_table(tmp_path):
    listener = rollout_batches('speaker_listener', copies=1, steps=6, seed=0)
    forager = [
        dataclasses.replace(b, arena='/arena_1') for b in rollout_batches('level_based_foraging', 1, 6, 0)
    ]
    bag = write_bag(tmp_path / 'bag', records(listener + forager), arenas=(ARENA, '/arena_1'))
    with pytest.raises(
        ValueError, match=r'observation rows of different widths \(13 in /arena_0, 18 in /arena_1\)'
    ):
        read_bag_steps(bag)
    assert len(read_bag_steps(bag, arenas=['/arena_1'])) == 5


def test_a_missing_bag_is_named(tmp_path):
    with pytest.raises(ValueError, match=f'no such bag: {tmp_path / "absent"}'):
        read_bag_steps(tmp_path / 'absent')
