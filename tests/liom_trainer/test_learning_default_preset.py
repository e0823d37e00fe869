"""At the default preset LIOM learns its opponent model and beats NOM on speaker-listener at 1M steps.

The suite's one in-process learning test (the longest test): its own file, so that a suite spread
over workers file by file (scripts/test.sh) runs the other files beside it.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from tests.learning_runs import final_return

from liom_trainer.config import TrainConfig
from liom_trainer.training import train

ENCODER_BUDGET = 1_000_000
UNINFORMED = 1.0 / 3.0
"""The observation term of a decoder that knows nothing of the goal colour (one-hot of three)."""


@pytest.mark.slow
@pytest.mark.timeout(3600)  # a hang guard: 1,111 s on a loaded 2-core machine
def test_at_the_default_preset_liom_models_the_speaker_and_beats_nom(tmp_path):
    """At the default preset LIOM learns its opponent model and beats NOM within 1M steps.

    The decoder reconstructs the speaker's private colour from LIOM's local history alone.

    On speaker-listener the default encoder reads its input times 10 without replay: seed 0
    reached an observation term of 0.101 by 1M steps and LIOM -10.15 (results/ablations/
    sl_input_scale); unscaled, Algorithm 1's single-chunk VAE batch left the term at 0.325 and
    LIOM level with NOM, and three replayed chunks (the earlier default) reached 0.070.
    Asserted: a term below 0.2 (the issue's bar) and LIOM above NOM, for seed 0.
    """
    for method in ('liom', 'nom'):
        config = TrainConfig.from_preset('default', method=method, seed=0, total_steps=ENCODER_BUDGET)
        train(config, tmp_path / method, progress_stream=None, log=lambda _: None)
    with (tmp_path / 'liom' / 'evaluation.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    first = float(rows[1]['observation_reconstruction'])
    final = float(np.mean([float(r['observation_reconstruction']) for r in rows[-3:]]))
    assert first > 0.9 * UNINFORMED, first
    assert final < 0.2, final
    returns = {method: final_return(tmp_path / method) for method in ('liom', 'nom')}
    assert returns['liom'] > returns['nom'], returns
