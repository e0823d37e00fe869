"""TensorBoard logs of training: the figures of ``evaluation.csv`` as scalars, mu(z) in the projector.

``liom train --tensorboard DIR`` and the trainer node's ``tensorboard_dir`` write here. Tags group
the figures (:func:`scalar_tag`): ``evaluation/`` the paper's protocol, ``update/`` the losses and
entropy of the updates since the previous row, ``training/`` the training episodes' return,
``progress/`` counters and steps/s. A NaN (the losses of row 0, before any update) is left out, so
a curve starts at its first value.

A log holds what the process that opened it writes from its ``first_step`` on: TensorBoard hides
the events an earlier process wrote at that step or later (the purge step of a restart), so a
resumed run never shows two curves over the same steps.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from liom_trainer.learner import METRICS

__all__ = ['EMBEDDING_TAG', 'TensorBoardLog', 'scalar_tag']

EMBEDDING_TAG = 'mu_z'
"""Tag of the embedding means in the projector."""

_PREFIXES = (('eval_', 'evaluation/'), ('train_', 'training/'))


def scalar_tag(name: str) -> str:
    """The TensorBoard tag of a figure named as its ``evaluation.csv`` column (or like one).

    ``eval_return_mean`` -> ``evaluation/return_mean``, ``value_loss`` -> ``update/value_loss``,
    ``train_return_mean`` -> ``training/return_mean``, anything else -> ``progress/<name>``.
    """
    for prefix, group in _PREFIXES:
        if name.startswith(prefix):
            return group + name.removeprefix(prefix)
    return ('update/' if name in METRICS else 'progress/') + name


class TensorBoardLog:
    """One run's TensorBoard event file (and projector files) in ``log_dir``.

    Raises:
        ValueError: ``log_dir`` exists and is not a directory.
    """

    def __init__(self, log_dir: Path, first_step: int = 0) -> None:
        if log_dir.exists() and not log_dir.is_dir():
            msg = f'TensorBoard log directory {log_dir} is a file'
            raise ValueError(msg)
        # Imported here: TensorBoard's writer takes about a second to import, which only a run
        # that logs should pay.
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(str(log_dir), purge_step=first_step)

    def add_scalars(self, step: int, values: Mapping[str, float]) -> None:
        """Log each figure of ``values`` (by column name, ``step`` itself skipped) at ``step``; flush."""
        for name, value in values.items():
            if name != 'step' and not math.isnan(value):
                self._writer.add_scalar(scalar_tag(name), float(value), global_step=step)
        # A row is written every few minutes at most: written out at once, it survives a kill.
        self._writer.flush()

    def add_embedding(
        self, step: int, mean: NDArray[np.float32], metadata: Mapping[str, NDArray[np.generic]]
    ) -> None:
        """Put ``mean`` (one row per state) in the projector at ``step``, labelled by ``metadata`` columns.

        Raises:
            ValueError: A metadata column has another length than ``mean``.
        """
        header = list(metadata)
        columns = [np.asarray(metadata[name]) for name in header]
        if any(column.shape != (len(mean),) for column in columns):
            shapes = {name: column.shape for name, column in zip(header, columns, strict=True)}
            msg = f'metadata columns {shapes} do not label {len(mean)} rows'
            raise ValueError(msg)
        rows = [[_label(value) for value in row] for row in zip(*columns, strict=True)]
        self._writer.add_embedding(
            mean, metadata=rows, metadata_header=header, global_step=step, tag=EMBEDDING_TAG
        )
        self._writer.flush()

    def close(self) -> None:
        """Write everything out and close the event file."""
        self._writer.close()


def _label(value: object) -> str:
    # Floats in full would make the projector's labels unreadable; ids and steps stay integers.
    return f'{value:.6g}' if isinstance(value, float | np.floating) else str(value)
