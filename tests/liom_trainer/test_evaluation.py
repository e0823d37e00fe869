"""Tests of liom_trainer.evaluation: the paper's protocol and the opponent's own return."""

from __future__ import annotations

import numpy as np
import pytest

from liom_env_node.environments import builtin_environment
from liom_trainer.config import TrainConfig
from liom_trainer.evaluation import evaluate
from liom_trainer.methods import method
from liom_trainer.training import build_arena, build_learner


@pytest.mark.parametrize(
    ('env', 'shared'), [('double_speaker_listener', True), ('level_based_foraging', False)]
)
def test_evaluation_reports_the_opponents_own_return(env: str, shared: bool) -> None:
    config = TrainConfig(env=env, method='nom', eval_episodes=40)
    spec = builtin_environment(env)
    learner = build_learner(config, spec, spec.spaces())
    result = evaluate(build_arena(config, spec, 40, seed=0), learner.model, method('nom'), seed=3)
    assert result.opponent_returns.shape == (40,)
    assert sorted(set(result.opponent_ids.tolist())) == list(range(10))
    if shared:
        np.testing.assert_array_equal(result.opponent_returns, result.returns)
    else:
        assert (result.opponent_returns >= 0).all()
        assert not np.array_equal(result.opponent_returns, result.returns)
