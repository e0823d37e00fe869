"""A bag's per-arena LIOM messages as validated batches, with the records that cannot be used counted.

A recorder stores what it received, malformed messages included. Everything that reads a bag for
its content (offline training, the export, the renders) goes through :func:`arena_batches`, which
turns each record into the :mod:`liom_msgs_py` batch of its topic and skips, counting them by topic
and reason in :class:`SkippedRecords`, the records that do not deserialise (``undecodable``), fail
validation (``malformed``) or name another arena than their topic's (``other arena``).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from liom_msgs_py import (
    AgentActionBatch,
    AgentEmbeddingBatch,
    AgentObservationBatch,
    MessageError,
    OpponentActionBatch,
    OpponentEpisodeBatch,
    OpponentObservationBatch,
    decode_agent_action,
    decode_agent_embedding,
    decode_agent_observation,
    decode_opponent_action,
    decode_opponent_episode,
    decode_opponent_observation,
    topics,
)
from liom_trainer.bags import message_counts, read_messages

__all__ = ['DECODERS', 'ArenaBatch', 'Batch', 'SkippedRecords', 'arena_batches', 'arena_streams']

Batch = (
    AgentObservationBatch
    | AgentActionBatch
    | AgentEmbeddingBatch
    | OpponentObservationBatch
    | OpponentActionBatch
    | OpponentEpisodeBatch
)
"""A batch of any per-arena LIOM topic."""

DECODERS: dict[str, Callable[[Any], Batch]] = {
    topics.AGENT_OBSERVATION: decode_agent_observation,
    topics.AGENT_ACTION: decode_agent_action,
    topics.AGENT_EMBEDDING: decode_agent_embedding,
    topics.OPPONENT_OBSERVATION: decode_opponent_observation,
    topics.OPPONENT_ACTION: decode_opponent_action,
    topics.OPPONENT_EPISODE: decode_opponent_episode,
}
"""Topic relative to its arena -> the decoder that validates its messages into a batch."""


@dataclass
class SkippedRecords:
    """Bag records left out, counted by topic and reason, with the first error of each.

    A recorder stores what it received, malformed messages included; readers of a bag skip what
    they cannot use instead of failing on it, and say what they skipped.
    """

    counts: dict[tuple[str, str], int] = field(default_factory=dict)
    """(topic, reason) -> records skipped."""
    first_error: dict[tuple[str, str], str] = field(default_factory=dict)
    """(topic, reason) -> the error of the first such record."""

    def add(self, topic: str, reason: str, error: str) -> None:
        """Count one skipped record."""
        key = (topic, reason)
        self.counts[key] = self.counts.get(key, 0) + 1
        self.first_error.setdefault(key, error)

    @property
    def total(self) -> int:
        """Records skipped in all."""
        return sum(self.counts.values())

    def lines(self) -> list[str]:
        """One line per (topic, reason): the count and the first error."""
        return [
            f'{topic}: {count} {reason} (first: {self.first_error[(topic, reason)]})'
            for (topic, reason), count in sorted(self.counts.items())
        ]

    def report(self, why: str) -> str:
        """What a command prints of them: a header saying ``why`` they were left out, then :meth:`lines`.

        Empty when nothing was skipped.
        """
        if not self.total:
            return ''
        return '\n'.join([f'skipped {self.total} records {why}:', *(f'  {line}' for line in self.lines())])


@dataclass(frozen=True)
class ArenaBatch:
    """One validated record of a bag."""

    arena: str
    """The arena namespace, e.g. ``/arena_0``."""
    stream: str
    """The topic relative to the arena, a key of :data:`DECODERS`."""
    batch: Batch
    stamp_ns: int
    """When the recorder received it."""

    @property
    def topic(self) -> str:
        """The full topic name."""
        return f'{self.arena}/{self.stream}'


def _split(topic: str, streams: Collection[str]) -> tuple[str, str] | None:
    """(arena, stream) of a per-arena topic among ``streams``; ``None`` for any other topic."""
    stream = next((suffix for suffix in streams if topic.endswith('/' + suffix)), None)
    if stream is None:
        return None
    return topic[: -len(stream) - 1], stream


def arena_streams(path: Path) -> dict[str, dict[str, int]]:
    """Messages the bag at ``path`` holds by arena and stream (topic relative to the arena), arenas sorted."""
    streams: dict[str, dict[str, int]] = {}
    for topic, count in message_counts(path).items():
        split = _split(topic, DECODERS)
        if split is not None:
            streams.setdefault(split[0], {})[split[1]] = count
    return dict(sorted(streams.items()))


def arena_batches(
    path: Path, skipped: SkippedRecords, streams: Collection[str] = tuple(DECODERS)
) -> Iterator[ArenaBatch]:
    """The records of ``streams`` (topics relative to an arena) in ``path``, in time order, validated.

    Records that do not deserialise, fail validation or name another arena than their topic's are
    counted in ``skipped`` and left out.

    Raises:
        ValueError: A stream is not a per-arena LIOM topic.
    """
    unknown = [s for s in streams if s not in DECODERS]
    if unknown:
        msg = f'{unknown} are not per-arena LIOM topics; choose from {list(DECODERS)}'
        raise ValueError(msg)
    chosen = [topic for topic in message_counts(path) if _split(topic, streams) is not None]
    if not chosen:  # the reader takes an empty selection for every topic
        return

    def undecodable(topic: str, error: str) -> None:
        skipped.add(topic, 'undecodable', error)

    for recorded in read_messages(path, chosen, on_undecodable=undecodable):
        split = _split(recorded.topic, streams)
        assert split is not None  # only the chosen topics are read
        arena, stream = split
        try:
            batch = DECODERS[stream](recorded.message)
        except MessageError as error:
            skipped.add(recorded.topic, 'malformed', str(error))
            continue
        if batch.arena != arena:
            skipped.add(recorded.topic, 'other arena', f'{batch.arena!r} on {recorded.topic}')
            continue
        yield ArenaBatch(arena, stream, batch, recorded.stamp_ns)
