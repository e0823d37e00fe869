"""What the learning tests read from a finished training run."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ['final_return']


def final_return(run: Path) -> float:
    """Mean evaluation return of the run's last three evaluations (300 episodes)."""
    with (run / 'evaluation.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    return float(np.mean([float(r['eval_return_mean']) for r in rows[-3:]]))
