"""``liom export``: a bag as a dataset, one Parquet row per (arena, copy, episode, step).

The rows are :func:`~liom_trainer.bag_steps.read_bag_steps`'s: the steps the trainer's join makes
of the bag, with the agent's embedding and the opponent's identity looked up on their key. Vector
fields are fixed-size lists (float32 observations and embeddings, int32 actions), so a reader gets
them as (rows, width) arrays. A column group the bag holds for no row (the embedding of a NOM
agent, the opponent's streams of a run without privileged topics) is left out; rows it is missing
for are null. Every column's meaning and unit is in the schema's field metadata and in
``docs/bags.md``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from liom_trainer.bag_batches import SkippedRecords
from liom_trainer.bag_steps import BagSteps, read_bag_steps

__all__ = ['COLUMNS', 'Column', 'ExportSummary', 'add_parser', 'export_parquet', 'steps_table']

FORMAT = 'liom-steps/1'
"""Written as the ``liom.format`` schema metadata; changes with any change of a column's meaning."""


@dataclass(frozen=True)
class Column:
    """One column of the export: what it holds and in which unit."""

    name: str
    description: str
    unit: str


COLUMNS = (
    Column('arena', 'arena namespace of the env node', '-'),
    Column('copy', 'environment copy inside the arena', 'index'),
    Column('episode', "the copy's episode counter (from 0)", 'index'),
    Column('step', 'time step t within the episode (from 0)', 'steps'),
    Column('observation', "the controlled agent's observation o_t", 'environment units'),
    Column('action', "the controlled agent's action a_t, one index per component", 'index'),
    Column('reward', 'the reward r_t that followed a_t', 'environment reward'),
    Column('terminated', 'the episode ended in a terminal state after a_t', '-'),
    Column('truncated', 'the episode was cut after a_t (time limit or lockstep timeout)', '-'),
    Column(
        'next_observation', 'o_{t+1}; the final observation when the episode ended here', 'environment units'
    ),
    Column('model_version', 'version of the model that chose a_t (0: the initial model)', '-'),
    Column('embedding_mean', 'mean of q(z_t | local history), mu(z_t)', 'latent units'),
    Column('embedding_log_var', 'log-variance of q(z_t | local history)', 'log(latent units squared)'),
    Column('opponent_observation', "the opponent's observation o_-1,t (privileged)", 'environment units'),
    Column('opponent_action', "the opponent's action a_-1,t (privileged)", 'index'),
    Column('opponent_set', 'the opponent set (the environment) the opponent is from (privileged)', '-'),
    Column('opponent_id', 'which member of the set played the episode, 0..9 (privileged)', 'index'),
)
"""Every column, in the order written."""


def _vectors(values: NDArray[np.generic], valid: NDArray[np.bool_] | None, item: pa.DataType) -> pa.Array:
    flat = pa.array(np.ascontiguousarray(values).reshape(-1), item)
    mask = None if valid is None else pa.array(~valid)
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1], mask=mask)


def steps_table(steps: BagSteps, metadata: dict[str, str] | None = None) -> pa.Table:
    """The export's table of ``steps`` (see :data:`COLUMNS`), with ``metadata`` in its schema."""
    arrays: dict[str, pa.Array] = {
        'arena': pa.array(steps.arena.tolist(), pa.string()),
        'copy': pa.array(steps.copy, pa.uint32()),
        'episode': pa.array(steps.episode, pa.uint64()),
        'step': pa.array(steps.step, pa.uint32()),
        'observation': _vectors(steps.observation, None, pa.float32()),
        'action': _vectors(steps.action, None, pa.int32()),
        'reward': pa.array(steps.reward, pa.float32()),
        'terminated': pa.array(steps.terminated, pa.bool_()),
        'truncated': pa.array(steps.truncated, pa.bool_()),
        'next_observation': _vectors(steps.next_observation, None, pa.float32()),
        'model_version': pa.array(steps.model_version, pa.uint64()),
    }
    if steps.has_embedding.any():
        arrays['embedding_mean'] = _vectors(steps.embedding_mean, steps.has_embedding, pa.float32())
        arrays['embedding_log_var'] = _vectors(steps.embedding_log_var, steps.has_embedding, pa.float32())
    if steps.has_opponent.any():
        arrays['opponent_observation'] = _vectors(
            steps.opponent_observation, steps.has_opponent, pa.float32()
        )
        arrays['opponent_action'] = _vectors(steps.opponent_action, steps.has_opponent, pa.int32())
    if steps.has_opponent_id.any():
        missing = ~steps.has_opponent_id
        arrays['opponent_set'] = pa.array(steps.opponent_set.tolist(), pa.string(), mask=missing)
        arrays['opponent_id'] = pa.array(steps.opponent_id, pa.uint32(), mask=missing)
    fields = [
        pa.field(c.name, arrays[c.name].type, metadata={'description': c.description, 'unit': c.unit})
        for c in COLUMNS
        if c.name in arrays
    ]
    schema = pa.schema(fields, metadata={'liom.format': FORMAT, **(metadata or {})})
    return pa.Table.from_arrays([arrays[f.name] for f in fields], schema=schema)


@dataclass(frozen=True)
class ExportSummary:
    """What an export wrote."""

    path: Path
    rows_by_arena: dict[str, int]
    columns: list[str]
    unjoined: dict[str, int]


def export_parquet(
    bag: Path, out: Path, skipped: SkippedRecords | None = None, arenas: Sequence[str] | None = None
) -> ExportSummary:
    """Write the steps of ``bag`` (of ``arenas``, or all) to the Parquet file ``out``.

    The file is written next to ``out`` and renamed, so a reader never sees half of it. Records that
    cannot be used are left out and counted in ``skipped`` (also written into the schema metadata
    as ``liom.skipped``).

    Raises:
        ValueError: No such bag or arena, arenas of different widths, or no complete step at all.
    """
    skipped = SkippedRecords() if skipped is None else skipped
    steps = read_bag_steps(bag, skipped, arenas)
    if not len(steps):
        msg = f'{bag} holds no complete step (an observation, its answer and the next observation)'
        raise ValueError(msg)
    skips = {f'{topic} {reason}': count for (topic, reason), count in sorted(skipped.counts.items())}
    table = steps_table(steps, {'liom.bag': bag.name, 'liom.skipped': json.dumps(skips)})
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + '.partial')
    pq.write_table(table, partial)
    partial.replace(out)
    arena, counts = np.unique(steps.arena, return_counts=True)
    return ExportSummary(
        out,
        {str(a): int(c) for a, c in zip(arena.tolist(), counts.tolist(), strict=True)},
        table.column_names,
        steps.unjoined,
    )


def _run(arguments: argparse.Namespace) -> int:
    bag: Path = arguments.bag
    out: Path = arguments.out or bag.with_name(bag.name + '.parquet')
    skipped = SkippedRecords()
    summary = export_parquet(bag, out, skipped, arguments.arena)
    rows = ', '.join(f'{arena} {count}' for arena, count in summary.rows_by_arena.items())
    print(f'wrote {summary.path}: {sum(summary.rows_by_arena.values())} rows ({rows})')
    print(f'columns: {", ".join(summary.columns)}')
    unjoined = {arena: count for arena, count in summary.unjoined.items() if count}
    if unjoined:
        keys = ', '.join(f'{arena} {count}' for arena, count in unjoined.items())
        print(f'keys of no complete step (such as the last tick of each copy): {keys}')
    if skipped.total:
        print(skipped.report('the bag holds but the export cannot use'))
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom export``."""
    parser = commands.add_parser(
        'export', help='write a bag as a dataset: one row per (arena, copy, episode, step)'
    )
    parser.add_argument('bag', type=Path, help='the bag directory')
    parser.add_argument('--format', choices=['parquet'], default='parquet', help='file format (parquet)')
    parser.add_argument('--out', type=Path, default=None, help='file to write (default: BAG.parquet)')
    parser.add_argument(
        '--arena', nargs='+', default=None, help='arenas to export, e.g. /arena_0 (default: all)'
    )
    parser.set_defaults(run=_run)
