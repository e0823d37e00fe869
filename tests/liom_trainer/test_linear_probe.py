"""The linear probe: held-out accuracy of a label read linearly off embeddings."""

from __future__ import annotations

import numpy as np
import pytest

from liom_env_node.environments import builtin_environment
from liom_trainer.analyses import embedding_probes
from liom_trainer.config import TrainConfig
from liom_trainer.evaluation import evaluate
from liom_trainer.linear_probe import linear_probe
from liom_trainer.methods import method
from liom_trainer.training import build_arena, build_learner


@pytest.mark.parametrize('classes', [3, 10])
def test_the_probe_reads_a_label_the_embedding_encodes_and_not_one_it_does_not(classes):
    rng = np.random.default_rng(classes)
    labels = rng.integers(classes, size=3000)
    noise = rng.normal(size=(3000, 12))
    encoded = noise.copy()
    encoded[:, :classes] += 4.0 * np.eye(classes)[labels]
    known = linear_probe(encoded, labels, seed=1)
    unknown = linear_probe(noise, labels, seed=1)
    assert known.accuracy > 0.95
    assert abs(unknown.accuracy - 1 / classes) < 0.05
    assert known.classes == unknown.classes == classes
    assert known.held_out == 900
    assert known.chance < 1.5 / classes


@pytest.mark.parametrize('env', ['speaker_listener', 'double_speaker_listener'])
def test_an_untrained_encoder_does_not_tell_the_colour_only_the_opponent_sees(env):
    config = TrainConfig(env=env, method='liom')
    spec = builtin_environment(env)
    model = build_learner(config, spec, spec.spaces()).model
    result = evaluate(build_arena(config, spec, 1000, 0), model, method('liom'), 0, keep_embeddings=True)
    assert result.embeddings is not None
    probes = embedding_probes(result.embeddings, 20, spec.opponent_private)
    assert probes.private is not None
    assert probes.private.classes == 3
    assert abs(probes.private.accuracy - probes.private.chance) < 0.1


@pytest.mark.parametrize(
    ('features', 'labels', 'held_out', 'match'),
    [
        (np.zeros((10, 2)), np.zeros(10, np.int64), 0.3, 'at least two distinct labels'),
        (np.zeros((10, 2)), np.arange(9), 0.3, r'one label per row, got \(10, 2\) and \(9,\)'),
        (np.zeros(10), np.arange(10), 0.3, 'features and one label per row'),
        (np.zeros((10, 2)), np.arange(10) % 2, 0.01, 'leaves an empty split'),
    ],
)
def test_a_probe_that_cannot_be_fitted_says_why(features, labels, held_out, match):
    with pytest.raises(ValueError, match=match):
        linear_probe(features, labels, held_out=held_out)


def test_chance_is_what_the_most_common_held_out_label_scores():
    rng = np.random.default_rng(5)
    labels = (rng.random(2000) < 0.2).astype(np.int64)  # 80% zeros
    score = linear_probe(rng.normal(size=(2000, 4)), labels, seed=2)
    held_out = labels[np.random.default_rng(2).permutation(2000)[:600]]
    assert score.chance == pytest.approx(max(np.mean(held_out == 0), np.mean(held_out == 1)))
    assert abs(score.accuracy - score.chance) < 0.03
