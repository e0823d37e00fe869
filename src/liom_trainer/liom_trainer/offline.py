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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from liom_agent_node.agent_model import load_execution_checkpoint, load_weights, model_weights
from liom_env_node.environments import load_environment
from liom_msgs_py.archive import write_archive
from liom_trainer.bag_batches import SkippedRecords, arena_batches
from liom_trainer.config import TrainConfig
from liom_trainer.learner import Chunk, Learner
from liom_trainer.stream_join import JOINED_TOPICS, ArenaStream, Joinable
from liom_trainer.training import build_learner, configure_compute

__all__ = [
    'DecoderAccuracy',
    'SkippedRecords',
    'add_parser',
    'bag_chunks',
    'decoder_accuracy',
    'train_opponent_model',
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
    for record in arena_batches(path, skipped, JOINED_TOPICS):
        stream = streams.get(record.arena)
        if stream is None:
            stream = streams[record.arena] = ArenaStream(
                learner.model,
                config.rollout_length,
                config.bootstrap_truncated,
                True,
                learner.opponent_widths,
            )
        try:
            stream.add(cast(Joinable, record.batch))  # only JOINED_TOPICS were read
        except (ValueError, IndexError) as error:
            skipped.add(record.topic, 'does not fit', str(error))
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
        encoder_input_scale=shapes.encoder_input_scale,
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
        print(skipped.report('the bags hold but training cannot use'))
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
