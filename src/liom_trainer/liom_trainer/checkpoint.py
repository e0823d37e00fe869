"""Resumable training checkpoints: weights, optimiser state, counters and configuration.

Random state needs no bytes here: at every checkpoint the trainer re-derives each random stream
(environments, opponent draws, action sampling, VAE noise) from (seed, segment), so the segment
counter stored below is the random state, and a resumed run continues exactly as an uninterrupted
one would.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from liom_agent_node.agent_model import load_weights, model_weights
from liom_msgs_py.archive import ArchiveError, read_archive, write_archive
from liom_trainer.config import TrainConfig
from liom_trainer.learner import Learner
from liom_trainer.normalization import ReturnStatistics, RewardScaler
from liom_trainer.optimizer import AdamState

__all__ = [
    'TRAINING_CHECKPOINT',
    'TrainingProgress',
    'load_training_checkpoint',
    'read_checkpoint_config',
    'read_checkpoint_progress',
    'save_training_checkpoint',
]

TRAINING_CHECKPOINT = 'liom-training'
"""Archive kind of a training checkpoint."""


@dataclass(frozen=True)
class TrainingProgress:
    """Counters of a run at a checkpoint."""

    step: int
    """Environment steps so far, summed over copies."""
    episodes: int
    """Training episodes completed."""
    updates: int
    """Gradient steps taken."""
    segment: int
    """Checkpoints written so far; also seeds the random streams of the next stretch."""
    csv_rows: int
    """Evaluation rows in the CSV that belong to this checkpoint."""
    wall_time: float
    """Seconds of training wall time so far."""
    model_version_base: int = 0
    """Added to the update count to number published models (trainer node): raised at each resume
    past any version published after the last checkpoint, so versions only ever increase."""


def save_training_checkpoint(
    path: Path, config: TrainConfig, learner: Learner, progress: TrainingProgress
) -> None:
    """Atomically write a training checkpoint."""
    arrays: dict[str, NDArray[Any]] = {}
    for prefix, module in learner.modules().items():
        arrays.update({f'{prefix}.{name}': value for name, value in model_weights(module).items()})
    if learner.return_statistics is not None:
        arrays['returns.statistics'] = learner.return_statistics.to_array()
    if learner.reward_scaler is not None:
        # Checkpoints are written where episodes restart: only the statistics are state.
        arrays['rewards.statistics'] = learner.reward_scaler.statistics.to_array()
    for index, state in enumerate(learner.optimizer.state):
        if state is not None:  # a group that has not stepped yet has no state
            for key in ('step', 'exp_avg', 'exp_avg_sq'):
                arrays[f'optimizer.{index}.{key}'] = getattr(state, key).detach().numpy().copy()
    write_archive(
        path, TRAINING_CHECKPOINT, arrays, {'config': config.to_json(), 'progress': asdict(progress)}
    )


def read_checkpoint_config(path: Path) -> TrainConfig:
    """The configuration stored in a training checkpoint.

    Raises:
        ArchiveError: The file is not a readable training checkpoint.
    """
    _, metadata = read_archive(path, TRAINING_CHECKPOINT)
    try:
        return TrainConfig.from_json(metadata['config'])
    except (KeyError, TypeError, ValueError) as error:
        msg = f'{path}: bad configuration in checkpoint: {error}'
        raise ArchiveError(msg) from error


def read_checkpoint_progress(path: Path) -> TrainingProgress:
    """The counters stored in a training checkpoint (no weights are loaded).

    Raises:
        ArchiveError: The file is not a readable training checkpoint.
    """
    _, metadata = read_archive(path, TRAINING_CHECKPOINT)
    try:
        return TrainingProgress(**metadata['progress'])
    except (KeyError, TypeError) as error:
        msg = f'{path}: bad progress record in checkpoint: {error}'
        raise ArchiveError(msg) from error


def load_training_checkpoint(path: Path, learner: Learner) -> TrainingProgress:
    """Load weights and optimiser state into ``learner``; return the stored progress.

    Raises:
        ArchiveError: The file is missing, damaged, of another kind, or its tensors do not fit
            ``learner`` (the message names the tensor and both shapes).
    """
    arrays, metadata = read_archive(path, TRAINING_CHECKPOINT)
    for prefix, module in learner.modules().items():
        head = f'{prefix}.'
        load_weights(module, {k[len(head) :]: v for k, v in arrays.items() if k.startswith(head)}, str(path))
    if learner.return_statistics is not None:
        learner.return_statistics = _statistics(arrays, 'returns', path)
    if learner.reward_scaler is not None:
        learner.reward_scaler = RewardScaler(_statistics(arrays, 'rewards', path))
    groups = len(learner.optimizer.flat)
    stored = {k for k in arrays if k.startswith('optimizer.')}
    if stored and stored != {
        f'optimizer.{i}.{key}' for i in range(groups) for key in ('step', 'exp_avg', 'exp_avg_sq')
    }:
        msg = f'{path}: optimiser state has entries {sorted(stored)}; this learner has {groups} groups'
        raise ArchiveError(msg)
    for i in range(groups):
        if f'optimizer.{i}.step' not in arrays:
            continue
        state = AdamState(
            *(
                torch.from_numpy(np.array(arrays[f'optimizer.{i}.{key}']))
                for key in ('step', 'exp_avg', 'exp_avg_sq')
            )
        )
        try:
            learner.optimizer.load_state(i, state)
        except ValueError as error:
            msg = f'{path}: {error}'
            raise ArchiveError(msg) from error
    try:
        return TrainingProgress(**metadata['progress'])
    except (KeyError, TypeError) as error:
        msg = f'{path}: bad progress record in checkpoint: {error}'
        raise ArchiveError(msg) from error


def _statistics(arrays: dict[str, NDArray[Any]], what: str, path: Path) -> ReturnStatistics:
    """The running statistics stored as ``<what>.statistics``.

    Raises:
        ArchiveError: They are missing (the learner normalises ``what``) or malformed.
    """
    key = f'{what}.statistics'
    if key not in arrays:
        msg = f'{path}: no {what} statistics, but this learner normalises {what}'
        raise ArchiveError(msg)
    try:
        return ReturnStatistics.from_array(arrays[key])
    except ValueError as error:
        raise ArchiveError(f'{path}: {error}') from error
