"""Tests of liom_trainer.export: the Parquet file read back with pyarrow and polars equals the bag."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from tests.bag_files import LATENT, bag_values, records, rollout_batches, write_bag
from tests.rollout_messages import ARENA

from liom_msgs_py import AgentActionBatch, OpponentActionBatch, OpponentEpisodeBatch, OpponentObservationBatch
from liom_trainer.cli import main
from liom_trainer.export import COLUMNS

REPO = Path(__file__).resolve().parents[2]


def _vectors(table: pa.Table, name: str) -> np.ndarray:
    column = table.column(name).combine_chunks()
    values: np.ndarray = column.flatten().to_numpy().reshape(len(column), column.type.list_size)
    return values


def test_the_file_reads_back_with_pyarrow_and_polars_equal_to_the_bag(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', records(rollout_batches('double_speaker_listener', 3, 70, seed=4)))
    out = tmp_path / 'steps.parquet'
    assert main(['export', str(bag), '--format', 'parquet', '--out', str(out)]) == 0
    values = bag_values(bag)
    keys = values.steps()
    assert f'wrote {out}: {len(keys)} rows ({ARENA} {len(keys)})' in capsys.readouterr().out

    table = pq.read_table(out)
    assert table.column_names == [c.name for c in COLUMNS]
    assert table.schema.field('observation').type == pa.list_(pa.float32(), 18)
    assert table.schema.field('action').type == pa.list_(pa.int32(), 2)
    assert table.schema.field('opponent_observation').type == pa.list_(pa.float32(), 16)
    assert table.schema.field('embedding_mean').type == pa.list_(pa.float32(), LATENT)
    assert table.schema.metadata[b'liom.bag'] == b'bag'
    assert table.num_rows == len(keys)
    read = list(
        zip(
            table.column('arena').to_pylist(),
            table.column('copy').to_pylist(),
            table.column('episode').to_pylist(),
            table.column('step').to_pylist(),
            strict=True,
        )
    )
    assert read == keys
    observation, action = _vectors(table, 'observation'), _vectors(table, 'action')
    mean, opponent_action = _vectors(table, 'embedding_mean'), _vectors(table, 'opponent_action')
    rewards = table.column('reward').to_numpy()
    for row, key in enumerate(keys):
        np.testing.assert_array_equal(observation[row], values.tick[key][0])
        np.testing.assert_array_equal(action[row], values.action[key])
        np.testing.assert_array_equal(mean[row], values.embedding[key][0])
        np.testing.assert_array_equal(opponent_action[row], values.opponent_action[key])
        successor = (*key[:3], key[3] + 1)
        following = values.final[successor][1] if successor in values.final else values.tick[successor][1]
        assert rewards[row] == np.float32(following)
    assert table.column('truncated').to_numpy().sum() == len(values.final) > 0

    frame = pl.read_parquet(out)
    assert frame.height == len(keys)
    assert frame.schema['observation'] == pl.Array(pl.Float32, 18)
    assert frame.schema['opponent_id'] == pl.UInt32
    np.testing.assert_array_equal(frame['observation'].to_numpy(), observation)
    np.testing.assert_array_equal(frame['embedding_log_var'].to_numpy(), _vectors(table, 'embedding_log_var'))
    ids = frame.select('arena', 'copy', 'episode', 'opponent_id').unique().sort('copy', 'episode').rows()
    assert ids == sorted(
        (a, c, e, i) for (a, c, e), (_, i) in values.opponent.items() if (a, c, e) in {k[:3] for k in keys}
    )


def test_a_bag_without_privileged_topics_or_embeddings_exports_what_it_has(tmp_path):
    private = (OpponentObservationBatch, OpponentActionBatch, OpponentEpisodeBatch)
    batches = [b for b in rollout_batches('speaker_listener', 2, 30, seed=0) if not isinstance(b, private)]
    batches = [b for b in batches if type(b).__name__ != 'AgentEmbeddingBatch']
    bag = write_bag(tmp_path / 'bag', records(batches))
    out = tmp_path / 'steps.parquet'
    assert main(['export', str(bag), '--out', str(out)]) == 0
    table = pq.read_table(out)
    assert table.column_names == [
        'arena', 'copy', 'episode', 'step', 'observation', 'action', 'reward',
        'terminated', 'truncated', 'next_observation', 'model_version',
    ]  # fmt: skip
    assert table.num_rows == len(bag_values(bag).steps()) == 2 * 30 - 2


def test_a_malformed_record_is_skipped_and_reported_and_the_rest_exported(tmp_path, capsys):
    batches = rollout_batches('speaker_listener', 2, 40, seed=3)
    clean = write_bag(tmp_path / 'clean', records(batches))
    recorded = records(batches)
    damaged = next(i for i, b in enumerate(batches) if isinstance(b, AgentActionBatch) and i > 30)
    topic, raw = recorded[damaged]
    recorded[damaged] = (topic, raw[:-6])  # cut short: it does not deserialise
    bag = write_bag(tmp_path / 'bag', recorded)
    out = tmp_path / 'steps.parquet'
    assert main(['export', str(bag), '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'skipped 1 records the bag holds but the export cannot use:' in printed
    assert f'{ARENA}/agent/action: 1 undecodable (first: ' in printed
    table = pq.read_table(out)
    assert json.loads(table.schema.metadata[b'liom.skipped']) == {f'{ARENA}/agent/action undecodable': 1}

    def keys(path: Path) -> set[tuple[int, int, int]]:
        frame = pl.read_parquet(path)
        return set(frame.select('copy', 'episode', 'step').rows())

    assert main(['export', str(clean), '--out', str(tmp_path / 'clean.parquet')]) == 0
    lost = batches[damaged].keys
    expected = keys(tmp_path / 'clean.parquet') - set(
        zip(lost.copy.tolist(), lost.episode.tolist(), lost.step.tolist(), strict=True)
    )
    assert keys(out) == expected
    assert len(expected) == table.num_rows == 2 * 40 - 2 - len(lost)


@pytest.mark.parametrize(
    ('arguments', 'error'),
    [
        (['{tmp}/absent'], 'no such bag: {tmp}/absent'),
        (['{tmp}/bag', '--arena', '/arena_9'], '{tmp}/bag holds no arena /arena_9 (it holds: /arena_0)'),
        (['{tmp}/empty'], '{tmp}/empty holds no complete step'),
    ],
)
def test_bad_input_stops_with_one_line(tmp_path, capsys, arguments, error):
    write_bag(tmp_path / 'bag', records(rollout_batches('speaker_listener', 1, 5, seed=0)))
    write_bag(tmp_path / 'empty', [])
    argv = ['export', *(a.format(tmp=tmp_path) for a in arguments)]
    assert main(argv) == 2
    assert capsys.readouterr().err.startswith(f'liom export: error: {error.format(tmp=tmp_path)}')
    assert not list(tmp_path.glob('*.parquet*'))


def test_the_docs_list_every_column_in_order_with_the_unit_the_file_records():
    text = (REPO / 'docs' / 'bags.md').read_text()
    documented = re.findall(r'^\| `(\w+)` \| [^|]+ \| ([^|]+) \|', text, re.MULTILINE)
    assert [(name, unit.strip()) for name, unit in documented] == [(c.name, c.unit) for c in COLUMNS]
