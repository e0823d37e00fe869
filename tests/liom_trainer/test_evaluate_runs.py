"""``liom evaluate``: trained runs' checkpoints played afresh, sampled and greedy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from liom_env_node.environments import builtin_environment
from liom_trainer.checkpoint import load_training_checkpoint
from liom_trainer.cli import main
from liom_trainer.config import TrainConfig
from liom_trainer.evaluate_runs import RunEvaluation, evaluate_run, format_evaluations, format_per_opponent
from liom_trainer.evaluation import evaluate
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor
from liom_trainer.training import build_arena, build_learner, train


@pytest.fixture(scope='module')
def fiom_run(tmp_path_factory):
    run = tmp_path_factory.mktemp('runs') / 'fiom'
    config = TrainConfig(method='fiom', num_envs=4, eval_every_episodes=40, eval_episodes=8, total_steps=2000)
    train(config, run, progress_stream=None, log=lambda _: None)
    return run, config


def test_a_run_is_evaluated_from_its_training_checkpoint_like_the_protocol(fiom_run):
    run, config = fiom_run
    (result,) = evaluate_run(run, 30, seed=5)
    assert (result.env, result.method, result.step) == ('speaker_listener', 'fiom', 2000)
    assert not result.greedy
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    load_training_checkpoint(run / 'checkpoint.npz', learner)
    direct = evaluate(build_arena(config, spec, 30, 5), learner.model, method('fiom'), 5)
    np.testing.assert_array_equal(result.result.returns, direct.returns)
    kept = evaluate(build_arena(config, spec, 30, 5), learner.model, method('fiom'), 5, keep_embeddings=True)
    assert kept.embeddings is not None
    assert result.embedding_norm == pytest.approx(np.linalg.norm(kept.embeddings.mean, axis=1).mean())
    assert result.embedding_peak == pytest.approx(np.abs(kept.embeddings.mean).max())
    assert evaluate_run(run, 30, seed=6)[0].result.returns.tolist() != direct.returns.tolist()
    sampled, greedy = evaluate_run(run, 30, seed=5, also_greedy=True)
    assert sampled.result.returns.tolist() == result.result.returns.tolist()
    assert greedy.greedy
    assert (
        greedy.result.returns.tolist()
        == evaluate_run(run, 30, seed=5, greedy=True)[0].result.returns.tolist()
    )


def test_greedy_acting_takes_each_states_most_probable_action():
    config = TrainConfig(env='double_speaker_listener', method='liom')
    spec = builtin_environment(config.env)
    model = build_learner(config, spec, spec.spaces()).model
    for greedy in (True, False):
        actor = ArenaActor(build_arena(config, spec, 64, 0), model, method('liom'), greedy=greedy)
        actor.reset(3)
        matches = []
        for _ in range(5):
            acted = actor.step()
            movement, message = np.split(acted.acting.logits, [5], axis=1)
            matches.append(acted.action == np.stack([movement.argmax(1), message.argmax(1)], axis=1))
        # An untrained policy is near uniform: sampling hits the argmax about a fifth of the time.
        assert np.all(matches) if greedy else np.mean(matches) < 0.5


def test_the_command_prints_sampled_and_greedy_rows(fiom_run, capsys):
    run, _ = fiom_run
    assert main(['evaluate', str(run), '--episodes', '12', '--seed', '2', '--greedy']) == 0
    out = capsys.readouterr().out
    assert f'| {run} | speaker_listener | fiom | 2,000 | sampled | 12 |' in out
    assert f'| {run} | speaker_listener | fiom | 2,000 | greedy | 12 |' in out


def test_a_directory_without_a_checkpoint_and_too_few_episodes_are_refused(fiom_run, tmp_path, capsys):
    assert main(['evaluate', str(tmp_path)]) == 2
    assert 'checkpoint.npz' in capsys.readouterr().err
    with pytest.raises(ValueError, match='episodes must be at least 2'):
        evaluate_run(fiom_run[0], 1, seed=0)


def test_a_method_without_an_encoder_reports_no_embedding_size(tmp_path):
    config = TrainConfig(method='nom')
    spec = builtin_environment(config.env)
    model = build_learner(config, spec, spec.spaces()).model
    result = evaluate(build_arena(config, spec, 8, 0), model, method('nom'), 0, keep_embeddings=True)
    row = RunEvaluation(tmp_path, config.env, 'nom', 0, False, result)
    assert np.isnan(row.embedding_norm)
    assert np.isnan(row.embedding_peak)
    assert format_evaluations([row]).endswith('| nan | nan |')


def test_per_opponent_rows_split_the_episodes_by_who_played_them(fiom_run, capsys):
    run, _ = fiom_run
    (result,) = evaluate_run(run, 40, seed=3)
    table = format_per_opponent([result]).splitlines()[2:]
    r = result.result
    assert len(table) == len(np.unique(r.opponent_ids)) > 1
    for row in table:
        cells = [cell.strip() for cell in row.strip('|').split('|')]
        played = r.opponent_ids == int(cells[2])
        assert int(cells[3]) == played.sum()
        assert float(cells[4].split(' +- ')[0]) == pytest.approx(r.returns[played].mean(), abs=5e-4)
        assert float(cells[5].split(' +- ')[0]) == pytest.approx(r.opponent_returns[played].mean(), abs=5e-4)
    assert sum(int(row.split('|')[4]) for row in table) == 40
    assert main(['evaluate', str(run), '--episodes', '40', '--seed', '3', '--per-opponent']) == 0
    assert "| opponent | episodes | return (mean +- 95% CI) | opponent's return |" in capsys.readouterr().out


def test_an_opponent_that_played_one_episode_has_no_interval(tmp_path):
    config = TrainConfig(method='nom', opponent_ids=(4,))
    spec = builtin_environment(config.env)
    model = build_learner(config, spec, spec.spaces()).model
    result = evaluate(build_arena(config, spec, 2, 0), model, method('nom'), 0)
    single = replace(
        result,
        returns=result.returns[:1],
        opponent_ids=result.opponent_ids[:1],
        opponent_returns=result.opponent_returns[:1],
    )
    (row,) = format_per_opponent([RunEvaluation(tmp_path, config.env, 'nom', 0, False, single)]).splitlines()[
        2:
    ]
    assert '| 4 | 1 |' in row
    assert row.endswith('+- nan |')


def test_a_run_is_evaluated_against_the_held_out_opponents_when_asked(fiom_run):
    run, config = fiom_run
    (held_out,) = evaluate_run(run, 30, seed=5, opponent_set='held_out')
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    load_training_checkpoint(run / 'checkpoint.npz', learner)
    other = replace(config, opponent_set='held_out')
    direct = evaluate(build_arena(other, spec, 30, 5), learner.model, method('fiom'), 5)
    np.testing.assert_array_equal(held_out.result.returns, direct.returns)
    (own,) = evaluate_run(run, 30, seed=5)
    assert own.result.returns.tolist() != held_out.result.returns.tolist()
    np.testing.assert_array_equal(own.result.opponent_ids, held_out.result.opponent_ids)
