"""The paper's analyses of trained runs: embeddings, their convergence, the decoder."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from matplotlib import image

from liom_env_node.environments import builtin_environment
from liom_trainer.analyses import convergence_distances, decoder_accuracy, private_labels, states_at
from liom_trainer.cli import main
from liom_trainer.config import TrainConfig
from liom_trainer.decoder import OpponentDecoder
from liom_trainer.decoder_opponent import evaluate_decoder_as_opponent
from liom_trainer.evaluation import EvaluationEmbeddings, evaluate
from liom_trainer.methods import method
from liom_trainer.training import build_arena, build_learner, train


def played(env: str, episodes: int = 60, method_name: str = 'liom') -> EvaluationEmbeddings:
    config = TrainConfig(env=env, method=method_name)
    spec = builtin_environment(env)
    model = build_learner(config, spec, spec.spaces()).model
    result = evaluate(
        build_arena(config, spec, episodes, 0), model, method(method_name), 0, keep_embeddings=True
    )
    assert result.embeddings is not None
    return result.embeddings


def always(decoder: OpponentDecoder, action: int) -> OpponentDecoder:
    """Make ``decoder`` put all probability on ``action`` in every component, whatever its input."""
    last = decoder.action_net[-1]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(-50.0)
        offset = 0
        for size in decoder.opponent_action_sizes:
            last.bias[offset + action] = 50.0
            offset += size
    return decoder


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Two tiny LIOM runs of speaker-listener (seeds 0 and 1)."""
    root = tmp_path_factory.mktemp('runs')
    for seed in (0, 1):
        config = TrainConfig(
            method='liom', seed=seed, num_envs=4, eval_every_episodes=40, eval_episodes=8, total_steps=2000
        )
        train(config, root / f'seed{seed}', progress_stream=None, log=lambda _: None)
    return [root / 'seed0', root / 'seed1']


def rows_of(path):
    with path.open() as stream:
        return list(csv.DictReader(stream))


def test_states_at_a_step_are_one_per_episode_in_episode_order():
    kept = played('speaker_listener', 30)
    rows = states_at(kept, 20)
    assert kept.episode[rows].tolist() == list(range(30))
    assert set(kept.step[rows].tolist()) == {19}
    with pytest.raises(ValueError, match='counted from 1, got 0'):
        states_at(kept, 0)
    with pytest.raises(ValueError, match='no episode lasted 26 steps'):
        states_at(kept, 26)


def test_the_private_label_is_the_goal_colour_the_opponent_sees():
    kept = played('double_speaker_listener', 30)
    labels = private_labels(kept, (8, 9, 10))
    assert set(labels.tolist()) <= {0, 1, 2}
    for episode in range(30):  # the goal does not change within an episode
        assert len(set(labels[kept.episode == episode].tolist())) == 1
    with pytest.raises(
        ValueError, match=r"columns \[0, 1, 2\] of the opponent's observation are not one-hot"
    ):
        private_labels(kept, (0, 1, 2))


def test_convergence_is_the_distance_of_each_step_to_the_last():
    kept = played('speaker_listener', 20)
    distances = convergence_distances(kept, 25)
    assert distances.shape == (20, 25)
    assert np.all(distances[:, -1] == 0)
    episode = kept.episode == 7
    mean = kept.mean[episode][np.argsort(kept.step[episode])].astype(np.float64)
    np.testing.assert_allclose(distances[7], np.linalg.norm(mean - mean[-1], axis=1), rtol=1e-6)


def test_the_decoder_as_the_opponent_plays_the_decoders_actions_and_gives_the_opponents_back():
    config = TrainConfig(env='double_speaker_listener', method='liom')
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    assert learner.decoder is not None
    decoder = always(learner.decoder, 3)
    arena = build_arena(config, spec, 40, 0)
    real = arena.opponents
    result = evaluate_decoder_as_opponent(
        arena, learner.model, decoder, method('liom'), 0, keep_embeddings=True
    )
    assert result.embeddings is not None
    assert np.all(result.embeddings.opponent_action == 3)
    assert arena.opponents is real
    own = evaluate(arena, learner.model, method('liom'), 0, keep_embeddings=True).embeddings
    assert own is not None
    assert not np.all(own.opponent_action == 3)  # the opponents' own policies act again
    np.testing.assert_array_equal(
        result.opponent_ids, evaluate(arena, learner.model, method('liom'), 0).opponent_ids
    )
    nom = build_learner(TrainConfig(env='double_speaker_listener', method='nom'), spec, spec.spaces()).model
    with pytest.raises(ValueError, match="a 'nom' model has no encoder"):
        evaluate_decoder_as_opponent(arena, nom, decoder, method('nom'), 0)


def test_decoder_accuracy_counts_the_states_where_it_names_the_opponents_action():
    config = TrainConfig(env='double_speaker_listener', method='liom')
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    assert learner.decoder is not None
    kept = played('double_speaker_listener', 200)
    decoder = always(learner.decoder, 0)
    share, per_component = decoder_accuracy(kept, decoder, 20)
    taken = kept.opponent_action[states_at(kept, 20)]
    assert share == pytest.approx(np.all(taken == 0, axis=1).mean())
    np.testing.assert_allclose(per_component, (taken == 0).mean(axis=0))
    assert 0 < share < 1


def test_each_analysis_writes_its_csv_and_png_for_the_runs_it_is_given(runs, tmp_path):
    paths = [str(run) for run in runs]
    for analysis in ('embeddings', 'convergence', 'decoder'):
        assert main(['analyse', analysis, *paths, '--episodes', '40', '--out', str(tmp_path)]) == 0
    points = rows_of(tmp_path / 'speaker_listener_liom_embeddings.csv')
    assert len(points) == 80
    assert {row['seed'] for row in points} == {'0', '1'}
    assert {row['private'] for row in points} <= {'0', '1', '2'}
    for row in points:
        float(row['pc1']), float(row['pc2'])
    probes = rows_of(tmp_path / 'speaker_listener_liom_embeddings_probe.csv')
    assert [(row['seed'], row['label']) for row in probes] == [
        ('0', 'opponent_id'),
        ('0', 'private'),
        ('1', 'opponent_id'),
        ('1', 'private'),
    ]
    assert all(row['held_out_rows'] == '12' for row in probes)
    convergence = rows_of(tmp_path / 'speaker_listener_liom_convergence.csv')
    assert [int(row['step']) for row in convergence] == list(range(1, 26))
    for row in convergence:
        assert float(row['mean']) == pytest.approx((float(row['seed0']) + float(row['seed1'])) / 2, abs=1e-4)
        assert float(row['ci95_low']) <= float(row['mean']) <= float(row['ci95_high'])
    assert float(convergence[-1]['mean']) == 0
    decoder = rows_of(tmp_path / 'speaker_listener_decoder.csv')
    assert [(row['method'], row['seed'], row['trained_steps']) for row in decoder] == [
        ('liom', '0', '2000'),
        ('liom', '1', '2000'),
    ]
    assert all(row['states_scored'] == '40' and 0 <= float(row['action_accuracy']) <= 1 for row in decoder)
    for name in ('liom_embeddings', 'liom_convergence', 'decoder'):
        picture = image.imread(tmp_path / f'speaker_listener_{name}.png')
        assert picture.ndim == 3
        assert picture.shape[0] > 300


def test_an_analysis_of_a_run_without_an_encoder_stops_naming_it(tmp_path, capsys):
    run = tmp_path / 'nom'
    config = TrainConfig(method='nom', num_envs=4, eval_every_episodes=40, eval_episodes=8, total_steps=500)
    train(config, run, progress_stream=None, log=lambda _: None)
    assert main(['analyse', 'embeddings', str(run), '--episodes', '20', '--out', str(tmp_path)]) == 2
    assert "a 'nom' model has no encoder, so no embeddings to analyse" in capsys.readouterr().err
    assert main(['analyse', 'decoder', str(run), '--episodes', '5', '--out', str(tmp_path)]) == 2
    assert '--episodes must be at least 10' in capsys.readouterr().err


def test_the_held_out_analysis_plays_every_run_against_both_opponent_sets(runs, tmp_path):
    paths = [str(run) for run in runs]
    assert main(['analyse', 'held-out', *paths, '--episodes', '30', '--out', str(tmp_path)]) == 0
    rows = rows_of(tmp_path / 'speaker_listener_held_out.csv')
    assert [(row['seed'], row['opponent_set']) for row in rows] == [
        ('0', 'training'),
        ('0', 'held_out'),
        ('1', 'training'),
        ('1', 'held_out'),
    ]
    assert all(0 <= float(row['decoder_accuracy']) <= 1 for row in rows)
    assert rows[0]['return_mean'] != rows[1]['return_mean']  # other speakers, other episodes
    assert image.imread(tmp_path / 'speaker_listener_held_out.png').ndim == 3
