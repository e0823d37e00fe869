"""LIOM learns what NOM cannot on speaker-listener, within a CI budget.

Fixed seed and budget, on the Euclidean-reward task the earlier results used: the `paper` preset
plus the three changes that kept training stable there (`--reward-scale 0.1 --bootstrap-truncated
--mmd-weight 3`, see the trainer README's history section). With them NOM's policy collapses to a
deterministic action early, while LIOM keeps exploring and improves. (At the default preset NOM
no longer collapses and LIOM's encoder has not yet identified the speaker at such budgets, so
LIOM does not beat NOM there at this budget: test_learning_default_preset.py does at 1M steps.)
The comparison uses the mean of the last
three evaluations (300 episodes each method), so that evaluation noise (about +-2.5 per
evaluation) cannot decide it.
"""

from __future__ import annotations

import pytest
from tests.learning_runs import final_return

from liom_trainer.config import TrainConfig
from liom_trainer.training import train

BUDGET = 200_000
MARGIN = 4.0
"""Return LIOM must beat NOM by (speaker-listener returns are sums of -distance over 25 steps)."""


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
        returns[method] = final_return(tmp_path / method)
    assert returns['liom'] > returns['nom'] + MARGIN, returns
