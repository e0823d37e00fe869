"""LIOM learns what NOM cannot on speaker-listener, within a CI budget.

Fixed seed and budget, on the Euclidean-reward task the earlier results used: the `paper` preset
plus the three changes that kept training stable there (`--reward-scale 0.1 --bootstrap-truncated
--mmd-weight 3`, see the trainer README's history section). With them NOM's policy collapses to a
deterministic action early, while LIOM keeps exploring and improves. (At the default preset NOM
no longer collapses and LIOM's encoder has not yet identified the speaker at such budgets, so
LIOM does not beat NOM there yet: results/ablations/.) The comparison uses the mean of the last
three evaluations (300 episodes each method), so that evaluation noise (about +-2.5 per
evaluation) cannot decide it.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from liom_trainer.config import TrainConfig
from liom_trainer.training import train

BUDGET = 200_000
MARGIN = 4.0
"""Return LIOM must beat NOM by (speaker-listener returns are sums of -distance over 25 steps)."""


def _final_return(run: Path) -> float:
    with (run / 'evaluation.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    return float(np.mean([float(r['eval_return_mean']) for r in rows[-3:]]))


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_liom_beats_nom_on_speaker_listener(tmp_path):
    returns = {}
    for method in ('liom', 'nom'):
        config = TrainConfig.from_preset(
            'paper',
            env='speaker_listener_euclidean',
            method=method,
            seed=0,
            total_steps=BUDGET,
            reward_scale=0.1,
            bootstrap_truncated=True,
            mmd_weight=3.0,
        )
        train(config, tmp_path / method, progress_stream=None, log=lambda _: None)
        returns[method] = _final_return(tmp_path / method)
    assert returns['liom'] > returns['nom'] + MARGIN, returns


ENCODER_BUDGET = 1_000_000
UNINFORMED = 1.0 / 3.0
"""The observation term of a decoder that knows nothing of the goal colour (one-hot of three)."""


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_at_the_default_preset_liom_models_the_speaker_and_beats_nom(tmp_path):
    """At the default preset LIOM learns its opponent model and beats NOM within 1M steps.

    The decoder reconstructs the speaker's private colour from LIOM's local history alone.

    With the IMQ kernel (the default), seed 0 reached an observation term of 0.070 by 1M steps
    and LIOM led NOM by 3.7 (mean of the last three evaluations; results/ablations/sl_imq); with
    the Gaussian kernel seeds 0-2 reached 0.069-0.131 and led by 0.4-3.2; with Algorithm 1's
    single-chunk VAE batch the term stayed at 0.325 and LIOM was level with NOM.
    Asserted: a term below 0.2 (the issue's bar) and LIOM above NOM, for seed 0.
    """
    for method in ('liom', 'nom'):
        config = TrainConfig(method=method, seed=0, total_steps=ENCODER_BUDGET)
        train(config, tmp_path / method, progress_stream=None, log=lambda _: None)
    with (tmp_path / 'liom' / 'evaluation.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    first = float(rows[1]['observation_reconstruction'])
    final = float(np.mean([float(r['observation_reconstruction']) for r in rows[-3:]]))
    assert first > 0.9 * UNINFORMED, first
    assert final < 0.2, final
    returns = {method: _final_return(tmp_path / method) for method in ('liom', 'nom')}
    assert returns['liom'] > returns['nom'], returns
