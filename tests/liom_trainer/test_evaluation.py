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


@pytest.mark.parametrize('env', ['speaker_listener', 'level_based_foraging'])
def test_kept_embeddings_are_one_row_per_state_visited_and_change_nothing_else(env: str) -> None:
    config = TrainConfig(env=env, method='liom', eval_episodes=12)
    spec = builtin_environment(env)
    model = build_learner(config, spec, spec.spaces()).model
    plain = evaluate(build_arena(config, spec, 12, seed=0), model, method('liom'), seed=4)
    kept = evaluate(
        build_arena(config, spec, 12, seed=0), model, method('liom'), seed=4, keep_embeddings=True
    )
    np.testing.assert_array_equal(kept.returns, plain.returns)
    assert plain.embeddings is None
    embeddings = kept.embeddings
    assert embeddings is not None
    assert embeddings.mean.shape == (embeddings.episode.size, config.latent_size)
    lengths = []
    for episode in range(12):
        rows = embeddings.episode == episode
        steps = embeddings.step[rows]
        np.testing.assert_array_equal(steps, np.arange(steps.size))  # every step, in order
        assert set(embeddings.opponent_id[rows].tolist()) == {int(plain.opponent_ids[episode])}
        lengths.append(steps.size)
        # The encoder's mean moves as the episode goes on.
        assert np.abs(np.diff(embeddings.mean[rows], axis=0)).max() > 0
    if env == 'speaker_listener':
        assert lengths == [25] * 12
    else:  # foraging ends early when the field is cleared; every episode lasts 1 to 50 steps
        assert all(1 <= n <= 50 for n in lengths)


def test_a_model_without_an_encoder_keeps_no_embeddings() -> None:
    config = TrainConfig(method='nom', eval_episodes=4)
    spec = builtin_environment('speaker_listener')
    model = build_learner(config, spec, spec.spaces()).model
    result = evaluate(
        build_arena(config, spec, 4, seed=0), model, method('nom'), seed=1, keep_embeddings=True
    )
    assert result.embeddings is None
