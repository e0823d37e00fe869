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


def test_entropy_and_deterministic_share_against_a_direct_computation():
    from liom_trainer.evaluation import policy_entropy_and_determinism

    logits = np.array(
        [[0.0, 0.0, 0.0, 0.0, 0.0], [20.0, 0.0, 0.0, 0.0, 0.0], [3.0, 1.0, 0.0, 0.0, 0.0]], np.float32
    )
    entropy, share = policy_entropy_and_determinism(logits, (5,))
    p = np.exp(logits.astype(np.float64))
    p /= p.sum(axis=1, keepdims=True)
    direct = -(p * np.log(p)).sum(axis=1)
    assert entropy == pytest.approx(direct.mean(), rel=1e-6)
    assert share == pytest.approx(1 / 3)  # only the second row puts more than 99% on one action
    # Two components: a row is deterministic only when both are.
    both, share_both = policy_entropy_and_determinism(
        np.concatenate([logits, logits[[1, 1, 0]]], axis=1), (5, 5)
    )
    assert share_both == pytest.approx(1 / 3)
    assert both == pytest.approx(entropy + direct[[1, 1, 0]].mean(), rel=1e-6)
