"""Bags written in-process from the messages an in-process rollout's nodes would publish (bag-reading tests).

The Recorder of ``tests.rollout_messages`` gives the env's and the agent's keyed streams; the agent's
embeddings and the env's opponent announcements are added here (random values on the right keys:
what the readers must carry through, not what a model would compute).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.serialization import serialize_message
from tests.model_configs import liom_config
from tests.rollout_messages import ARENA, Recorder

from liom_agent_node.agent_model import AgentModel
from liom_env_node.environments import builtin_environment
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
    encode_agent_action,
    encode_agent_embedding,
    encode_agent_observation,
    encode_opponent_action,
    encode_opponent_episode,
    encode_opponent_observation,
    topics,
)
from liom_trainer.bags import BagWriter, read_messages
from liom_trainer.config import TrainConfig
from liom_trainer.methods import method
from liom_trainer.recorder_node import RECORDABLE
from liom_trainer.rollout import ArenaActor
from liom_trainer.training import build_arena

LATENT = 4
"""Width of the embeddings written here."""

TOPICS: dict[type, tuple[str, Any]] = {
    AgentObservationBatch: (topics.AGENT_OBSERVATION, encode_agent_observation),
    AgentActionBatch: (topics.AGENT_ACTION, encode_agent_action),
    AgentEmbeddingBatch: (topics.AGENT_EMBEDDING, encode_agent_embedding),
    OpponentObservationBatch: (topics.OPPONENT_OBSERVATION, encode_opponent_observation),
    OpponentActionBatch: (topics.OPPONENT_ACTION, encode_opponent_action),
    OpponentEpisodeBatch: (topics.OPPONENT_EPISODE, encode_opponent_episode),
}
"""Batch type -> (topic relative to the arena, encoder)."""


def rollout_batches(environment: str, copies: int, steps: int, seed: int) -> list[Any]:
    """An untrained LIOM agent's rollout as the env and agent nodes would publish it, in order."""
    spec = builtin_environment(environment)
    spaces = spec.spaces()
    model = AgentModel(
        liom_config(
            spaces.controlled_observation_dim, spaces.controlled_action_sizes, environment=environment
        )
    )
    actor = ArenaActor(build_arena(TrainConfig(env=environment), spec, copies, seed), model, method('liom'))
    actor.reset(seed=seed)
    recorder = Recorder(actor)
    for _ in range(steps):
        actor.step()
    rng = np.random.default_rng(seed)
    batches: list[Any] = []
    for batch in recorder.messages:
        live = isinstance(batch, AgentObservationBatch) and not (batch.terminated | batch.truncated).any()
        if live and (batch.keys.step == 0).any():
            starts = batch.keys.step == 0
            batches.append(
                OpponentEpisodeBatch(
                    ARENA,
                    batch.keys.copy[starts],
                    batch.keys.episode[starts],
                    environment,
                    rng.integers(0, 10, int(starts.sum()), dtype=np.uint32),
                )
            )
        batches.append(batch)
        if isinstance(batch, AgentActionBatch):
            shape = (len(batch), LATENT)
            mean, log_var = rng.normal(size=shape), rng.normal(size=shape)
            batches.append(
                AgentEmbeddingBatch(ARENA, batch.keys, mean.astype(np.float32), log_var.astype(np.float32))
            )
    return batches


def records(batches: list[Any]) -> list[tuple[str, bytes]]:
    """(full topic, CDR bytes) of each batch, on its arena's topic."""
    out = []
    for stamp, batch in enumerate(batches):
        topic, encode = TOPICS[type(batch)]
        out.append((f'{batch.arena}/{topic}', serialize_message(encode(batch, stamp))))
    return out


def write_bag(path: Path, recorded: list[tuple[str, bytes]], arenas: tuple[str, ...] = (ARENA,)) -> Path:
    """A bag of every per-arena topic of ``arenas`` holding ``recorded`` (topic, CDR bytes), in order."""
    bag = BagWriter(path)
    for arena in arenas:
        for topic, (message_type, qos) in RECORDABLE.items():
            if not topic.startswith('/'):
                bag.add_topic(f'{arena}/{topic}', f'liom_msgs/msg/{message_type.__name__}', qos())
    for stamp, (topic, raw) in enumerate(recorded):
        bag.write(topic, stamp, raw)
    bag.close()
    return path


Key = tuple[str, int, int, int]
"""(arena, copy, episode, step)."""


@dataclass
class BagValues:
    """What a bag holds by key, read message by message through the project's reader (no join)."""

    tick: dict[Key, tuple[NDArray[np.float32], float]] = field(default_factory=dict)
    """Live observations: (o_t, r_{t-1})."""
    final: dict[Key, tuple[NDArray[np.float32], float, bool, bool]] = field(default_factory=dict)
    """Final observations: (o, r, terminated, truncated)."""
    action: dict[Key, NDArray[np.int32]] = field(default_factory=dict)
    model_version: dict[Key, int] = field(default_factory=dict)
    embedding: dict[Key, tuple[NDArray[np.float32], NDArray[np.float32]]] = field(default_factory=dict)
    opponent_observation: dict[Key, NDArray[np.float32]] = field(default_factory=dict)
    opponent_action: dict[Key, NDArray[np.int32]] = field(default_factory=dict)
    opponent: dict[tuple[str, int, int], tuple[str, int]] = field(default_factory=dict)

    def steps(self) -> list[Key]:
        """The keys a row should exist for: answered, with the next observation (tick or final) in."""
        return sorted(
            key
            for key in self.action
            if key in self.tick
            and ((*key[:3], key[3] + 1) in self.tick or (*key[:3], key[3] + 1) in self.final)
        )


def _keys(arena: str, keys: Any) -> list[Key]:
    return [
        (arena, c, e, t)
        for c, e, t in zip(keys.copy.tolist(), keys.episode.tolist(), keys.step.tolist(), strict=True)
    ]


def bag_values(path: Path) -> BagValues:
    """Every valid record of ``path`` by key (records that do not decode or validate are left out)."""
    decoders: dict[str, Any] = {
        'AgentObservation': decode_agent_observation,
        'AgentAction': decode_agent_action,
        'AgentEmbedding': decode_agent_embedding,
        'OpponentObservation': decode_opponent_observation,
        'OpponentAction': decode_opponent_action,
        'OpponentEpisode': decode_opponent_episode,
    }
    values = BagValues()
    for recorded in read_messages(path, on_undecodable=lambda topic, error: None):
        decode = decoders.get(recorded.msgtype.rsplit('/', 1)[-1])
        if decode is None:
            continue
        try:
            batch: Any = decode(recorded.message)
        except MessageError:
            continue
        if isinstance(batch, OpponentEpisodeBatch):
            for c, e, o in zip(
                batch.copy.tolist(), batch.episode.tolist(), batch.opponent_id.tolist(), strict=True
            ):
                values.opponent[(batch.arena, c, e)] = (batch.opponent_set, o)
            continue
        for row, key in enumerate(_keys(batch.arena, batch.keys)):
            if isinstance(batch, AgentObservationBatch):
                if batch.terminated[row] or batch.truncated[row]:
                    flags = (bool(batch.terminated[row]), bool(batch.truncated[row]))
                    values.final[key] = (batch.observation[row], float(batch.reward[row]), *flags)
                else:
                    values.tick[key] = (batch.observation[row], float(batch.reward[row]))
            elif isinstance(batch, AgentActionBatch):
                values.action[key] = batch.action[row]
                values.model_version[key] = batch.model_version
            elif isinstance(batch, AgentEmbeddingBatch):
                values.embedding[key] = (batch.mean[row], batch.log_var[row])
            elif isinstance(batch, OpponentObservationBatch):
                values.opponent_observation[key] = batch.observation[row]
            else:
                values.opponent_action[key] = batch.action[row]
    return values
