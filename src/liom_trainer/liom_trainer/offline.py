"""The offline path: train the opponent model (encoder + decoder) from recorded bags, evaluate it.

A bag recorded from a run (``liom launch record``) holds each arena's local and privileged
streams. They go through the same join as live topics (:class:`~liom_trainer.stream_join.ArenaStream`)
into the same chunks, and each chunk is one :meth:`Learner.update` with the policy held fixed:
the recorded actions were chosen by another policy, so only the VAE loss (9) is learned from
them. The evaluation reports the decoder's action-prediction accuracy on a held-out bag: the
opponent's action is predicted from its observation and the embedding mean mu(z_t) that the
encoder computed from the controlled agent's local history (paper §5.4, Fig. 5: at t = 20).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from liom_agent_node.agent_model import load_execution_checkpoint, load_weights, model_weights
from liom_env_node.environments import load_environment
from liom_msgs_py import (
    MessageError,
    decode_agent_action,
    decode_agent_observation,
    decode_opponent_action,
    decode_opponent_observation,
)
from liom_msgs_py.archive import write_archive
from liom_trainer.bags import read_messages
from liom_trainer.config import TrainConfig
from liom_trainer.learner import Chunk, Learner
from liom_trainer.stream_join import ArenaStream
from liom_trainer.training import build_learner, configure_compute

__all__ = [
    'DecoderAccuracy',
    'SkippedRecords',
    'add_parser',
    'bag_chunks',
    'decoder_accuracy',
    'train_opponent_model',
]

_DECODE = {
    'agent/observation': ('add_observation', decode_agent_observation),
    'agent/action': ('add_action', decode_agent_action),
    'opponent/observation': ('add_opponent_observation', decode_opponent_observation),
    'opponent/action': ('add_opponent_action', decode_opponent_action),
}


@dataclass
class SkippedRecords:
    """Bag records left out of training, counted by topic and reason, with the first error of each.

    A recorder stores what it received, malformed messages included; offline training skips what it
    cannot use instead of failing on it, and says what it skipped.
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


def bag_chunks(
    path: Path, learner: Learner, skipped: SkippedRecords | None = None
) -> Iterator[tuple[Chunk, np.ndarray]]:
    """Every chunk of every arena in a bag, in recording order, with its episode steps (T, E).

    Records that are not valid messages, fail validation, name another arena than their topic's or
    do not fit the learner's sizes are skipped and counted in ``skipped``, as the trainer node drops
    such messages live.
    """
    streams: dict[str, ArenaStream] = {}
    config = learner.config
    skipped = SkippedRecords() if skipped is None else skipped

    def undecodable(topic: str, error: str) -> None:
        skipped.add(topic, 'undecodable', error)

    for recorded in read_messages(path, on_undecodable=undecodable):
        topic = recorded.topic
        name = next((suffix for suffix in _DECODE if topic.endswith('/' + suffix)), None)
        if name is None:
            continue
        arena = topic[: -len(name) - 1]
        method, decode = _DECODE[name]
        try:
            batch = decode(recorded.message)
        except MessageError as error:
            skipped.add(topic, 'malformed', str(error))
            continue
        if batch.arena != arena:
            skipped.add(topic, 'other arena', f'{batch.arena!r} on {topic}')
            continue
        stream = streams.get(arena)
        if stream is None:
            stream = streams[arena] = ArenaStream(
                learner.model,
                config.rollout_length,
                config.bootstrap_truncated,
                True,
                learner.opponent_widths,
            )
        try:
            getattr(stream, method)(batch)
        except (ValueError, IndexError) as error:
            skipped.add(topic, 'does not fit', str(error))
            continue
        while stream.ready():
            chunk = stream.chunk()
            yield chunk, stream.chunk_steps


@dataclass(frozen=True)
class DecoderAccuracy:
    """How often the decoder's most likely opponent action is the one the opponent took."""

    overall: float
    at_step: dict[int, float]
    """Accuracy by episode step t."""
    predictions: int


def decoder_accuracy(learner: Learner, bag: Path, skipped: SkippedRecords | None = None) -> DecoderAccuracy:
    """The decoder's action-prediction accuracy on a bag, from mu(z_t) (no sampling).

    Records :func:`bag_chunks` cannot use are counted in ``skipped``.
    """
    decoder = learner.decoder
    if decoder is None:
        msg = 'a model without an opponent model has no decoder to evaluate'
        raise ValueError(msg)
    hits: dict[int, list[float]] = {}
    with torch.no_grad():
        for chunk, steps in bag_chunks(bag, learner, skipped):
            embedding = learner.embed(chunk)
            assert embedding is not None
            length = chunk.action.shape[0]
            mean = embedding.mean[:length]
            predicted = decoder.action(chunk.opponent_observation, mean).mode()
            correct = (predicted == chunk.opponent_action).all(dim=-1)
            for t, row in zip(steps.reshape(-1).tolist(), correct.reshape(-1).tolist(), strict=True):
                hits.setdefault(int(t), []).append(float(row))
    everything = [h for values in hits.values() for h in values]
    if not everything:
        msg = f'{bag}: no complete steps to evaluate on'
        raise ValueError(msg)
    return DecoderAccuracy(
        overall=float(np.mean(everything)),
        at_step={t: float(np.mean(v)) for t, v in sorted(hits.items())},
        predictions=len(everything),
    )


def train_opponent_model(
    checkpoint: Path,
    bags: list[Path],
    held_out: Path,
    epochs: int,
    seed: int = 0,
    skipped: SkippedRecords | None = None,
    **settings: Any,
) -> tuple[Learner, list[DecoderAccuracy]]:
    """Train encoder + decoder on ``bags`` for ``epochs`` passes; accuracy on ``held_out`` after each.

    The encoder starts from the execution checkpoint's (the agent that was recorded), the decoder
    from scratch; the policy is loaded and never changed. Records that cannot be used are skipped
    and counted once per bag in ``skipped`` (see :func:`bag_chunks`).

    Raises:
        ValueError: A bag is missing, or the checkpoint has no opponent model.
    """
    missing = [str(bag) for bag in [*bags, held_out] if not bag.exists()]
    if missing:  # checked before the first epoch, not when its bag is reached
        msg = f'no such bag: {", ".join(missing)}'
        raise ValueError(msg)
    agent = load_execution_checkpoint(checkpoint)
    shapes = agent.config
    if not shapes.has_encoder:
        msg = f'{checkpoint}: a {shapes.method} model has no opponent model to train'
        raise ValueError(msg)
    config = TrainConfig(
        env=shapes.environment,
        method=shapes.method,
        seed=seed,
        hidden_size=shapes.hidden_size,
        lstm_size=shapes.lstm_size,
        latent_dim=shapes.latent_dim,
        **settings,
    )
    configure_compute(config)
    spec = load_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    load_weights(learner.model, model_weights(agent), str(checkpoint))
    history = [decoder_accuracy(learner, held_out, skipped)]
    for epoch in range(epochs):
        for bag in bags:
            for chunk, _ in bag_chunks(bag, learner, skipped if epoch == 0 else None):
                learner.update(chunk, train_policy=False)
        history.append(decoder_accuracy(learner, held_out))
    return learner, history


def _run(arguments: argparse.Namespace) -> int:
    skipped = SkippedRecords()
    learner, history = train_opponent_model(
        arguments.checkpoint, arguments.bags, arguments.held_out, arguments.epochs, arguments.seed, skipped
    )
    if skipped.total:
        print(f'skipped {skipped.total} records the bags hold but training cannot use:')
        for line in skipped.lines():
            print(f'  {line}')
    for epoch, accuracy in enumerate(history):
        at = accuracy.at_step.get(20)
        print(
            f'epoch {epoch}: decoder action accuracy on {arguments.held_out} {accuracy.overall:.3f} '
            f'({accuracy.predictions} predictions), at t = 20 {"n/a" if at is None else f"{at:.3f}"}'
        )
    if arguments.out is not None:
        arrays = {
            f'{prefix}.{name}': value
            for prefix, module in learner.modules().items()
            for name, value in model_weights(module).items()
        }
        write_archive(
            arguments.out,
            'liom-opponent-model',
            arrays,
            {'config': learner.config.to_json(), 'accuracy': json.loads(json.dumps(history[-1].__dict__))},
        )
        print(f'wrote {arguments.out}')
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom train-from-bags``."""
    parser = commands.add_parser('train-from-bags', help='train the opponent model from recorded bags')
    parser.add_argument(
        '--checkpoint', type=Path, required=True, help='agent.npz of the recorded agent (LIOM)'
    )
    parser.add_argument('--bags', type=Path, nargs='+', required=True, help='bags to train on')
    parser.add_argument('--held-out', type=Path, required=True, help='bag to report the accuracy on')
    parser.add_argument('--epochs', type=int, default=5, help='passes over the training bags')
    parser.add_argument('--seed', type=int, default=0, help='seed of the decoder and the VAE noise')
    parser.add_argument('--out', type=Path, default=None, help='write the trained encoder + decoder here')
    parser.set_defaults(run=_run)
