"""Conversion between liom_msgs messages and the batches of :mod:`liom_msgs_py.batches`.

Encoders take a validated batch and a stamp in nanoseconds; decoders take a received message and
return a validated batch or raise :class:`MessageError`. Array fields are copied through the
buffer protocol (``array.array`` on the message side), never element by element.
"""

from __future__ import annotations

import array
import json
import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from numpy.typing import DTypeLike, NDArray

from liom_msgs.msg import (
    AgentAction,
    AgentEmbedding,
    AgentObservation,
    ModelUpdate,
    OpponentAction,
    OpponentEpisode,
    OpponentObservation,
    Tensor,
)
from liom_msgs_py.batches import (
    AgentActionBatch,
    AgentEmbeddingBatch,
    AgentObservationBatch,
    ModelWeights,
    OpponentActionBatch,
    OpponentEpisodeBatch,
    OpponentObservationBatch,
    StepKeys,
)
from liom_msgs_py.checksum import model_checksum
from liom_msgs_py.errors import MessageError
from liom_msgs_py.validation import require_rows

__all__ = [
    'decode_agent_action',
    'decode_agent_embedding',
    'decode_agent_observation',
    'decode_model_update',
    'decode_opponent_action',
    'decode_opponent_episode',
    'decode_opponent_observation',
    'encode_agent_action',
    'encode_agent_embedding',
    'encode_agent_observation',
    'encode_model_update',
    'encode_opponent_action',
    'encode_opponent_episode',
    'encode_opponent_observation',
]

# array.array type codes matching the rosidl sequence element types.
_TYPECODE = {
    np.dtype(np.float32): 'f',
    np.dtype(np.int32): 'i',
    np.dtype(np.uint32): 'I',
    np.dtype(np.uint64): 'Q',
}


def _wire(values: NDArray[Any]) -> array.array[Any]:
    out = array.array(_TYPECODE[values.dtype])
    out.frombytes(np.ascontiguousarray(values).tobytes())
    return out


def _numpy(values: Any, dtype: DTypeLike) -> NDArray[Any]:
    # Received sequences are array.array (fast path); hand-built messages may hold lists.
    if isinstance(values, array.array):
        return np.frombuffer(values, dtype=dtype) if len(values) else np.zeros(0, dtype)
    return np.asarray(values, dtype=dtype).reshape(-1)


def _stamp(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def _put_keys(msg: Any, arena: str, keys: StepKeys, stamp_ns: int) -> None:
    msg.header.stamp = _stamp(stamp_ns)
    msg.arena = arena
    msg.copy = _wire(keys.copy)
    msg.episode = _wire(keys.episode)
    msg.step = _wire(keys.step)


def _get_keys(msg: Any) -> StepKeys:
    return StepKeys(
        copy=_numpy(msg.copy, np.uint32),
        episode=_numpy(msg.episode, np.uint64),
        step=_numpy(msg.step, np.uint32),
    )


def _rows(msg: Any, name: str, dim: int, dtype: DTypeLike) -> NDArray[Any]:
    flat = _numpy(getattr(msg, name), dtype)
    return require_rows(f'{type(msg).__name__}.{name}', flat, len(msg.copy), dim)


def encode_agent_observation(batch: AgentObservationBatch, stamp_ns: int) -> AgentObservation:
    """Return the AgentObservation message for ``batch``, stamped ``stamp_ns``."""
    msg = AgentObservation()
    _put_keys(msg, batch.arena, batch.keys, stamp_ns)
    msg.observation_dim = batch.observation.shape[1]
    msg.observation = _wire(batch.observation)
    msg.reward = _wire(batch.reward)
    msg.terminated = batch.terminated.tolist()
    msg.truncated = batch.truncated.tolist()
    return msg


def decode_agent_observation(msg: AgentObservation) -> AgentObservationBatch:
    """Return the validated batch carried by ``msg``; raise :class:`MessageError` if malformed."""
    return AgentObservationBatch(
        arena=msg.arena,
        keys=_get_keys(msg),
        observation=_rows(msg, 'observation', msg.observation_dim, np.float32),
        reward=_numpy(msg.reward, np.float32),
        terminated=np.asarray(msg.terminated, dtype=np.bool_),
        truncated=np.asarray(msg.truncated, dtype=np.bool_),
    )


def encode_agent_action(batch: AgentActionBatch, stamp_ns: int) -> AgentAction:
    """Return the AgentAction message for ``batch``, stamped ``stamp_ns``."""
    msg = AgentAction()
    _put_keys(msg, batch.arena, batch.keys, stamp_ns)
    msg.action_dim = batch.action.shape[1]
    msg.action = _wire(batch.action)
    msg.model_version = batch.model_version
    return msg


def decode_agent_action(msg: AgentAction) -> AgentActionBatch:
    """Return the validated batch carried by ``msg``; raise :class:`MessageError` if malformed."""
    return AgentActionBatch(
        arena=msg.arena,
        keys=_get_keys(msg),
        action=_rows(msg, 'action', msg.action_dim, np.int32),
        model_version=msg.model_version,
    )


def encode_agent_embedding(batch: AgentEmbeddingBatch, stamp_ns: int) -> AgentEmbedding:
    """Return the AgentEmbedding message for ``batch``, stamped ``stamp_ns``."""
    msg = AgentEmbedding()
    _put_keys(msg, batch.arena, batch.keys, stamp_ns)
    msg.latent_dim = batch.mean.shape[1]
    msg.mean = _wire(batch.mean)
    msg.log_var = _wire(batch.log_var)
    msg.model_version = batch.model_version
    return msg


def decode_agent_embedding(msg: AgentEmbedding) -> AgentEmbeddingBatch:
    """Return the validated batch carried by ``msg``; raise :class:`MessageError` if malformed."""
    return AgentEmbeddingBatch(
        arena=msg.arena,
        keys=_get_keys(msg),
        mean=_rows(msg, 'mean', msg.latent_dim, np.float32),
        log_var=_rows(msg, 'log_var', msg.latent_dim, np.float32),
        model_version=msg.model_version,
    )


def encode_opponent_observation(batch: OpponentObservationBatch, stamp_ns: int) -> OpponentObservation:
    """Return the OpponentObservation message for ``batch``, stamped ``stamp_ns``."""
    msg = OpponentObservation()
    _put_keys(msg, batch.arena, batch.keys, stamp_ns)
    msg.observation_dim = batch.observation.shape[1]
    msg.observation = _wire(batch.observation)
    return msg


def decode_opponent_observation(msg: OpponentObservation) -> OpponentObservationBatch:
    """Return the validated batch carried by ``msg``; raise :class:`MessageError` if malformed."""
    return OpponentObservationBatch(
        arena=msg.arena,
        keys=_get_keys(msg),
        observation=_rows(msg, 'observation', msg.observation_dim, np.float32),
    )


def encode_opponent_action(batch: OpponentActionBatch, stamp_ns: int) -> OpponentAction:
    """Return the OpponentAction message for ``batch``, stamped ``stamp_ns``."""
    msg = OpponentAction()
    _put_keys(msg, batch.arena, batch.keys, stamp_ns)
    msg.action_dim = batch.action.shape[1]
    msg.action = _wire(batch.action)
    return msg


def decode_opponent_action(msg: OpponentAction) -> OpponentActionBatch:
    """Return the validated batch carried by ``msg``; raise :class:`MessageError` if malformed."""
    return OpponentActionBatch(
        arena=msg.arena,
        keys=_get_keys(msg),
        action=_rows(msg, 'action', msg.action_dim, np.int32),
    )


def encode_opponent_episode(batch: OpponentEpisodeBatch, stamp_ns: int) -> OpponentEpisode:
    """Return the OpponentEpisode message for ``batch``, stamped ``stamp_ns``."""
    msg = OpponentEpisode()
    msg.header.stamp = _stamp(stamp_ns)
    msg.arena = batch.arena
    msg.copy = _wire(batch.copy)
    msg.episode = _wire(batch.episode)
    msg.opponent_set = batch.opponent_set
    msg.opponent_id = _wire(batch.opponent_id)
    return msg


def decode_opponent_episode(msg: OpponentEpisode) -> OpponentEpisodeBatch:
    """Return the validated batch carried by ``msg``; raise :class:`MessageError` if malformed."""
    return OpponentEpisodeBatch(
        arena=msg.arena,
        copy=_numpy(msg.copy, np.uint32),
        episode=_numpy(msg.episode, np.uint64),
        opponent_set=msg.opponent_set,
        opponent_id=_numpy(msg.opponent_id, np.uint32),
    )


def encode_model_update(weights: ModelWeights, stamp_ns: int) -> ModelUpdate:
    """Return the ModelUpdate message for ``weights`` with its checksum, stamped ``stamp_ns``."""
    msg = ModelUpdate()
    msg.header.stamp = _stamp(stamp_ns)
    msg.version = weights.version
    msg.environment = weights.environment
    msg.method = weights.method
    msg.config_json = json.dumps(weights.config, sort_keys=True)
    msg.tensors = [
        Tensor(
            name=name,
            shape=_wire(np.asarray(value.shape, dtype=np.uint32)),
            data=_wire(value.reshape(-1)),
        )
        for name, value in weights.tensors.items()
    ]
    msg.checksum = model_checksum(weights.tensors)
    msg.trained_arenas = list(weights.trained_arenas)
    msg.rollout_length = weights.rollout_length
    msg.learned_arenas = list(weights.learned_chunks)
    msg.learned_chunks = _wire(np.asarray(list(weights.learned_chunks.values()), dtype=np.uint64))
    return msg


def _learned_chunks(msg: ModelUpdate) -> dict[str, int]:
    chunks = _numpy(msg.learned_chunks, np.uint64)
    if len(msg.learned_arenas) != chunks.shape[0]:
        names = len(msg.learned_arenas)
        text = f'ModelUpdate has {names} learned_arenas but {chunks.shape[0]} learned_chunks'
        raise MessageError(text)
    return {arena: int(count) for arena, count in zip(msg.learned_arenas, chunks, strict=True)}


def decode_model_update(msg: ModelUpdate) -> ModelWeights:
    """Return the weights carried by ``msg`` after checking sizes, names and checksum.

    Raises:
        MessageError: A tensor's data does not fill its shape, a name repeats, the configuration
            is not a JSON object, a value is not finite, or the checksum does not match.

    """
    tensors: dict[str, NDArray[np.float32]] = {}
    for tensor in msg.tensors:
        field = f'ModelUpdate.tensors[{tensor.name!r}]'
        if tensor.name in tensors:
            raise MessageError(f'{field} appears twice')
        shape = tuple(int(v) for v in _numpy(tensor.shape, np.uint32))
        data = _numpy(tensor.data, np.float32)
        if data.shape[0] != math.prod(shape):
            msg_text = f'{field}.data has {data.shape[0]} values, shape {shape} needs {math.prod(shape)}'
            raise MessageError(msg_text)
        tensors[tensor.name] = data.reshape(shape)
    try:
        config = json.loads(msg.config_json)
    except json.JSONDecodeError as exc:
        raise MessageError(f'ModelUpdate.config_json is not valid JSON: {exc}') from exc
    if not isinstance(config, dict):
        raise MessageError('ModelUpdate.config_json must be a JSON object')
    weights = ModelWeights(
        version=msg.version,
        environment=msg.environment,
        method=msg.method,
        config=config,
        tensors=tensors,
        trained_arenas=tuple(msg.trained_arenas),
        rollout_length=msg.rollout_length,
        learned_chunks=_learned_chunks(msg),
    )
    expected = model_checksum(weights.tensors)
    if msg.checksum != expected:
        raise MessageError(f'ModelUpdate.checksum is {msg.checksum!r}, the tensors hash to {expected!r}')
    return weights
