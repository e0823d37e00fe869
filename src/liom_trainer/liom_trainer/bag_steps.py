"""A bag as a table of steps: one row per (arena, copy, episode, step), every stream aligned on it.

The four streams a learner reads are joined by the trainer's own join
(:class:`~liom_trainer.stream_join.TransitionJoin`), so a row is exactly the transition the trainer
would learn from: o_t, a_t, r_t, the done flags of the step and o_{t+1} (the episode's final
observation when it ended with the step), with the opponent's o_-1,t and a_-1,t when the arena's
privileged streams were recorded. The agent's embedding of step t and the opponent that played
the episode are then looked up on the row's key. :mod:`liom_trainer.export` writes the table as
Parquet, :mod:`liom_trainer.render` draws episodes from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from liom_msgs_py import AgentEmbeddingBatch, OpponentEpisodeBatch, topics
from liom_trainer.bag_batches import SkippedRecords, arena_batches, arena_streams
from liom_trainer.stream_join import JOINED_TOPICS, Joinable, Transition, TransitionJoin

__all__ = ['BagSteps', 'read_bag_steps']

Scalar = TypeVar('Scalar', bound=np.generic)


@dataclass(frozen=True)
class BagSteps:
    """One row per joined step of a bag, sorted by (arena, copy, episode, step), as NumPy columns.

    A group of columns the bag holds for some rows only (the embedding, the opponent's streams, its
    identity) comes with a ``has_*`` mask; its values are zero where the mask is false, and its
    width is 0 when the bag holds it for no row.
    """

    arena: NDArray[np.str_]
    copy: NDArray[np.uint32]
    episode: NDArray[np.uint64]
    step: NDArray[np.uint32]
    observation: NDArray[np.float32]
    """o_t, (rows, observation width)."""
    action: NDArray[np.int32]
    """a_t, (rows, action components)."""
    reward: NDArray[np.float32]
    """r_t, the reward that followed a_t."""
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    next_observation: NDArray[np.float32]
    """o_{t+1}; the episode's final observation where the episode ended with this step."""
    model_version: NDArray[np.uint64]
    """The model version that chose a_t."""
    embedding_mean: NDArray[np.float32]
    """mu(z_t), (rows, latent width)."""
    embedding_log_var: NDArray[np.float32]
    has_embedding: NDArray[np.bool_]
    opponent_observation: NDArray[np.float32]
    opponent_action: NDArray[np.int32]
    has_opponent: NDArray[np.bool_]
    opponent_set: NDArray[np.str_]
    opponent_id: NDArray[np.uint32]
    has_opponent_id: NDArray[np.bool_]
    unjoined: dict[str, int] = field(default_factory=dict)
    """Arena -> keys seen that are part of no row (e.g. each copy's last tick of the recording)."""

    def __len__(self) -> int:
        """Return the number of rows."""
        return int(self.copy.shape[0])

    def select(self, rows: NDArray[np.bool_] | NDArray[np.intp]) -> BagSteps:
        """The rows a boolean mask marks (in order), or the rows of an index array (in its order)."""
        columns: dict[str, Any] = {
            name: value[rows] for name, value in vars(self).items() if isinstance(value, np.ndarray)
        }
        return dataclasses.replace(self, **columns)


@dataclass
class _Arena:
    join: TransitionJoin
    embeddings: dict[tuple[int, int, int], tuple[NDArray[np.float32], NDArray[np.float32]]] = field(
        default_factory=dict
    )
    latent_width: int | None = None
    opponents: dict[tuple[int, int], tuple[str, int]] = field(default_factory=dict)


def _add_embedding(state: _Arena, batch: AgentEmbeddingBatch) -> None:
    width = batch.mean.shape[1]
    if state.latent_width is None:
        state.latent_width = width
    if width != state.latent_width:
        msg = f'embedding rows have {width} values, earlier messages had {state.latent_width}'
        raise ValueError(msg)
    keys = zip(batch.keys.copy.tolist(), batch.keys.episode.tolist(), batch.keys.step.tolist(), strict=True)
    for row, key in enumerate(keys):
        state.embeddings[key] = (batch.mean[row], batch.log_var[row])


def _add_opponents(state: _Arena, batch: OpponentEpisodeBatch) -> None:
    for copy, episode, opponent in zip(
        batch.copy.tolist(), batch.episode.tolist(), batch.opponent_id.tolist(), strict=True
    ):
        state.opponents[(copy, episode)] = (batch.opponent_set, opponent)


def read_bag_steps(
    path: Path, skipped: SkippedRecords | None = None, arenas: Collection[str] | None = None
) -> BagSteps:
    """Every joined step of the bag at ``path`` (of ``arenas``, or of every arena it holds).

    An arena's rows carry the opponent's streams when the bag holds messages of both
    ``opponent/observation`` and ``opponent/action`` for it; a step then joins once both are in, as
    for a learner with a decoder. Records that cannot be used are counted in ``skipped`` (see
    :func:`~liom_trainer.bag_batches.arena_batches`), and messages whose rows have another width
    than the stream's earlier ones as ``does not fit``.

    Raises:
        ValueError: ``path`` is not a bag, an arena named is not in it, or two arenas have streams
            of different widths (which one table of fixed-width columns cannot hold).
    """
    if not path.exists():
        msg = f'no such bag: {path}'
        raise ValueError(msg)
    held = arena_streams(path)
    chosen = list(held) if arenas is None else list(arenas)
    missing = [a for a in chosen if a not in held]
    if missing:
        msg = f'{path} holds no arena {", ".join(missing)} (it holds: {", ".join(held) or "none"})'
        raise ValueError(msg)
    skipped = SkippedRecords() if skipped is None else skipped
    states = {
        arena: _Arena(
            TransitionJoin(privileged=all(held[arena].get(s, 0) > 0 for s in topics.PRIVILEGED_TOPICS[:2]))
        )
        for arena in chosen
    }
    for record in arena_batches(path, skipped):
        state = states.get(record.arena)
        if state is None:
            continue
        try:
            if record.stream in JOINED_TOPICS:
                state.join.add(cast(Joinable, record.batch))  # the stream says which batch it is
            elif isinstance(record.batch, AgentEmbeddingBatch):
                _add_embedding(state, record.batch)
            elif isinstance(record.batch, OpponentEpisodeBatch):
                _add_opponents(state, record.batch)
        except (ValueError, IndexError) as error:
            skipped.add(record.topic, 'does not fit', str(error))
    return _table(states)


def _table(states: dict[str, _Arena]) -> BagSteps:
    rows: list[tuple[str, Transition]] = [
        (arena, transition)
        for arena, state in states.items()
        for copy in state.join.copies
        for transition in state.join.take(copy)
    ]
    rows.sort(key=lambda row: (row[0], row[1].copy, row[1].episode, row[1].step))
    steps = [t for _, t in rows]
    arena_of = [a for a, _ in rows]
    embeddings = [states[a].embeddings.get((t.copy, t.episode, t.step)) for a, t in rows]
    opponents = [states[a].opponents.get((t.copy, t.episode)) for a, t in rows]
    has_opponent = np.array([t.opponent_observation.size > 0 for t in steps], np.bool_)
    return BagSteps(
        arena=np.array(arena_of, np.str_),
        copy=np.array([t.copy for t in steps], np.uint32),
        episode=np.array([t.episode for t in steps], np.uint64),
        step=np.array([t.step for t in steps], np.uint32),
        observation=_rows('observation', arena_of, [t.observation for t in steps], np.float32),
        action=_rows('action', arena_of, [t.action for t in steps], np.int32),
        reward=np.array([t.reward for t in steps], np.float32),
        terminated=np.array([t.done and not t.truncated for t in steps], np.bool_),
        truncated=np.array([t.truncated for t in steps], np.bool_),
        next_observation=_rows('observation', arena_of, [t.last_observation for t in steps], np.float32),
        model_version=np.array([t.model_version for t in steps], np.uint64),
        embedding_mean=_rows(
            'embedding', arena_of, [None if e is None else e[0] for e in embeddings], np.float32
        ),
        embedding_log_var=_rows(
            'embedding', arena_of, [None if e is None else e[1] for e in embeddings], np.float32
        ),
        has_embedding=np.array([e is not None for e in embeddings], np.bool_),
        opponent_observation=_rows(
            'opponent observation',
            arena_of,
            [t.opponent_observation if t.opponent_observation.size else None for t in steps],
            np.float32,
        ),
        opponent_action=_rows(
            'opponent action',
            arena_of,
            [t.opponent_action if t.opponent_action.size else None for t in steps],
            np.int32,
        ),
        has_opponent=has_opponent,
        opponent_set=np.array(['' if o is None else o[0] for o in opponents], np.str_),
        opponent_id=np.array([0 if o is None else o[1] for o in opponents], np.uint32),
        has_opponent_id=np.array([o is not None for o in opponents], np.bool_),
        unjoined={arena: state.join.pending for arena, state in states.items()},
    )


def _rows(
    what: str, arenas: Sequence[str], values: Sequence[NDArray[np.generic] | None], dtype: type[Scalar]
) -> NDArray[Scalar]:
    """Stack per-row vectors into a matrix, zero rows where a value is missing.

    Raises:
        ValueError: Rows of two arenas have different widths.
    """
    widths: dict[int, str] = {}
    for arena, value in zip(arenas, values, strict=True):
        if value is not None:
            widths.setdefault(int(value.shape[0]), arena)
    if len(widths) > 1:
        found = ', '.join(f'{width} in {arena}' for width, arena in sorted(widths.items()))
        msg = f'the arenas have {what} rows of different widths ({found}); export one arena at a time'
        raise ValueError(msg)
    width = next(iter(widths), 0)
    matrix = np.zeros((len(values), width), dtype)
    for row, value in enumerate(values):
        if value is not None:
            matrix[row] = value
    return matrix
