"""LIOM learns something NOM cannot, on speaker-listener, within a CI budget.

Fixed seed and budget; A2C learning rate 1e-4, the low end of the paper's search range (its
reported 3e-4 makes both learners collapse early on this seed and budget, see the trainer README).
Both runs are deterministic on a given machine. LIOM's advantage is asserted on the mean of the
last three evaluations (300 episodes) so that evaluation noise (+-2.5 per evaluation) cannot
decide it.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from liom_trainer.config import TrainConfig
from liom_trainer.training import train

BUDGET = 400_000
MARGIN = 2.0
"""Return LIOM must beat NOM by (speaker-listener returns are sums of -distance over 25 steps)."""


def _final_return(run: Path) -> float:
    with (run / 'evaluation.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    return float(np.mean([float(r['eval_return_mean']) for r in rows[-3:]]))


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_liom_beats_nom_on_speaker_listener(tmp_path):
    returns = {}
    for method in ('liom', 'nom'):
        config = TrainConfig(method=method, seed=0, total_steps=BUDGET, a2c_learning_rate=1e-4)
        train(config, tmp_path / method, progress_stream=None, log=lambda _: None)
        returns[method] = _final_return(tmp_path / method)
    assert returns['liom'] > returns['nom'] + MARGIN, returns
