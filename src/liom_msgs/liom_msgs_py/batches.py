"""Typed, validated NumPy batches, one class per liom_msgs message.

A batch is what a node works with; the codec turns it into a message and back. Every batch checks
itself on construction, so a producer cannot publish, and a consumer cannot accept, a batch with
mismatched sizes, repeated copies or non-finite values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from liom_msgs_py.errors import MessageError
from liom_msgs_py.validation import require_finite, require_length, require_unique

__all__ = [
    'AgentActionBatch',
    'AgentEmbeddingBatch',
    'AgentObservationBatch',
    'ModelWeights',
    'OpponentActionBatch',
    'OpponentEpisodeBatch',
    'OpponentObservationBatch',
    'StepKeys',
]


def _vector(values: ArrayLike, dtype: DTypeLike) -> NDArray[Any]:
    return np.ascontiguousarray(np.asarray(values).reshape(-1), dtype=dtype)


def _matrix(qualified: str, values: ArrayLike, rows: int, dtype: DTypeLike) -> NDArray[Any]:
    array = np.ascontiguousarray(values, dtype=dtype)
    if array.ndim != 2 or array.shape[0] != rows:
        msg = f'{qualified} has shape {array.shape}, expected ({rows}, dim): one row per copy'
        raise MessageError(msg)
    return array


def _set(obj: object, name: str, value: object) -> None:
    # Batches are frozen; __post_init__ stores the normalised arrays once.
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class StepKeys:
    """The (copy, episode, step) key of every entry of a message; entry i is row i."""

    copy: NDArray[np.uint32]
    episode: NDArray[np.uint64]
    step: NDArray[np.uint32]

    def __post_init__(self) -> None:
        """Normalise dtypes; lengths and uniqueness are checked by the owning batch."""
        _set(self, 'copy', _vector(self.copy, np.uint32))
        _set(self, 'episode', _vector(self.episode, np.uint64))
        _set(self, 'step', _vector(self.step, np.uint32))

    def __len__(self) -> int:
        """Return the number of entries."""
        return int(self.copy.shape[0])

    def check(self, message: str) -> None:
        """Raise :class:`MessageError` unless the three arrays align and copies are unique."""
        n = len(self)
        require_length(f'{message}.episode', self.episode, n)
        require_length(f'{message}.step', self.step, n)
        require_unique(f'{message}.copy', self.copy)


@dataclass(frozen=True)
class _KeyedBatch:
    message: ClassVar[str]
    arena: str
    keys: StepKeys

    def __post_init__(self) -> None:
        self.keys.check(self.message)

    def __len__(self) -> int:
        return len(self.keys)

    def _field(self, name: str) -> str:
        return f'{self.message}.{name}'


@dataclass(frozen=True)
class AgentObservationBatch(_KeyedBatch):
    """o_{1,t}, r_{1,t-1} and done flags of one lockstep tick (message AgentObservation)."""

    message: ClassVar[str] = 'AgentObservation'
    observation: NDArray[np.float32]
    reward: NDArray[np.float32]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]

    def __post_init__(self) -> None:
        """Check sizes and finiteness of every field."""
        super().__post_init__()
        n = len(self)
        obs = _matrix(self._field('observation'), self.observation, n, np.float32)
        _set(self, 'observation', require_finite(self._field('observation'), obs))
        reward = require_length(self._field('reward'), _vector(self.reward, np.float32), n)
        _set(self, 'reward', require_finite(self._field('reward'), reward))
        for name in ('terminated', 'truncated'):
            flags = _vector(getattr(self, name), np.bool_)
            _set(self, name, require_length(self._field(name), flags, n))


@dataclass(frozen=True)
class _ActionBatch(_KeyedBatch):
    action: NDArray[np.int32]

    def __post_init__(self) -> None:
        super().__post_init__()
        action = _matrix(self._field('action'), self.action, len(self), np.int32)
        if (action < 0).any():
            rows = np.flatnonzero((action < 0).any(axis=1)).tolist()
            msg = f'{self._field("action")} has negative action indices (rows {rows})'
            raise MessageError(msg)
        _set(self, 'action', action)


@dataclass(frozen=True)
class AgentActionBatch(_ActionBatch):
    """a_{1,t} answering observation entries, with the model version (message AgentAction)."""

    message: ClassVar[str] = 'AgentAction'
    model_version: int = 0


@dataclass(frozen=True)
class OpponentActionBatch(_ActionBatch):
    """The opponent's a_{-1,t}, privileged (message OpponentAction)."""

    message: ClassVar[str] = 'OpponentAction'


@dataclass(frozen=True)
class AgentEmbeddingBatch(_KeyedBatch):
    """Mean and log-variance of q(z_t | local history) (message AgentEmbedding)."""

    message: ClassVar[str] = 'AgentEmbedding'
    mean: NDArray[np.float32]
    log_var: NDArray[np.float32]
    model_version: int = 0

    def __post_init__(self) -> None:
        """Check that mean and log-variance have one finite row per entry and equal widths."""
        super().__post_init__()
        n = len(self)
        mean = require_finite(self._field('mean'), _matrix(self._field('mean'), self.mean, n, np.float32))
        log_var = require_finite(
            self._field('log_var'), _matrix(self._field('log_var'), self.log_var, n, np.float32)
        )
        if mean.shape != log_var.shape:
            msg = f'{self._field("log_var")} has shape {log_var.shape}, mean has {mean.shape}'
            raise MessageError(msg)
        _set(self, 'mean', mean)
        _set(self, 'log_var', log_var)


@dataclass(frozen=True)
class OpponentObservationBatch(_KeyedBatch):
    """The opponent's o_{-1,t}, privileged (message OpponentObservation)."""

    message: ClassVar[str] = 'OpponentObservation'
    observation: NDArray[np.float32]

    def __post_init__(self) -> None:
        """Check that there is one finite observation row per entry."""
        super().__post_init__()
        obs = _matrix(self._field('observation'), self.observation, len(self), np.float32)
        _set(self, 'observation', require_finite(self._field('observation'), obs))


@dataclass(frozen=True)
class OpponentEpisodeBatch:
    """Which opponent policy plays each listed episode, privileged (message OpponentEpisode)."""

    message: ClassVar[str] = 'OpponentEpisode'
    arena: str
    copy: NDArray[np.uint32]
    episode: NDArray[np.uint64]
    opponent_set: str
    opponent_id: NDArray[np.uint32]

    def __post_init__(self) -> None:
        """Check that copy, episode and opponent_id align and copies are unique."""
        _set(self, 'copy', require_unique(f'{self.message}.copy', _vector(self.copy, np.uint32)))
        n = int(self.copy.shape[0])
        for name, dtype in (('episode', np.uint64), ('opponent_id', np.uint32)):
            values = _vector(getattr(self, name), dtype)
            _set(self, name, require_length(f'{self.message}.{name}', values, n))

    def __len__(self) -> int:
        """Return the number of entries."""
        return int(self.copy.shape[0])


@dataclass(frozen=True)
class ModelWeights:
    """An execution-time model: named float32 tensors plus what identifies them (ModelUpdate)."""

    message: ClassVar[str] = 'ModelUpdate'
    version: int
    environment: str
    method: str
    config: dict[str, Any]
    tensors: dict[str, NDArray[np.float32]] = field(default_factory=dict)
    trained_arenas: tuple[str, ...] = ()
    """The arena of every chunk learned from since the previous update (empty: none)."""
    rollout_length: int = 0
    """Steps per copy in each of those chunks: the ticks of its arena each one learned from."""
    learned_chunks: dict[str, int] = field(default_factory=dict)
    """Arena -> chunks learned from since the trainer started (empty: a trainer that does not say)."""

    def __post_init__(self) -> None:
        """Check that every tensor is finite and float32-convertible."""
        if self.version < 0:
            msg = f'{self.message}.version is {self.version}, expected >= 0'
            raise MessageError(msg)
        tensors = {}
        for name, value in self.tensors.items():
            array = np.ascontiguousarray(value, dtype=np.float32)
            require_finite(f'{self.message}.tensors[{name!r}]', array.reshape(-1))
            tensors[name] = array
        _set(self, 'tensors', tensors)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Return each tensor's shape by name, for comparison with a loaded model."""
        return {name: tuple(value.shape) for name, value in self.tensors.items()}
