"""The in-process trainer: CSV protocol, checkpoints, resuming, export, and the command line."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from liom_agent_node.agent_model import load_execution_checkpoint
from liom_env_node.environments import builtin_environment
from liom_msgs_py.archive import ArchiveError
from liom_trainer.analyses import decoder_accuracy
from liom_trainer.checkpoint import load_training_checkpoint, save_training_checkpoint
from liom_trainer.cli import config_from_arguments, main, train_parser
from liom_trainer.config import (
    OPPONENT_MODEL_FIELDS,
    PRESETS,
    TrainConfig,
    command_line_options,
    preset_values,
)
from liom_trainer.evaluation import evaluate
from liom_trainer.methods import method
from liom_trainer.run_lock import RunDirectoryLock
from liom_trainer.training import CSV_COLUMNS, build_arena, build_learner, segment_seeds, train


# Speaker-listener with 4 copies: 4 episodes per 100 steps, an evaluation every 1,000 steps.
def _small(**changes: Any) -> TrainConfig:
    return TrainConfig(num_envs=4, eval_every_episodes=40, eval_episodes=8, **changes)


TIMING_COLUMNS = ('wall_time_s', 'steps_per_second')


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline='') as stream:
        return list(csv.DictReader(stream))


def _without_timing(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows]


def _weights(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files if name != '__metadata__'}


def test_a_run_logs_the_evaluation_protocol_and_exports_the_agent(tmp_path):
    # Without the stagger every 100 steps of the 4 copies finish 4 episodes: the schedule is exact.
    config = _small(total_steps=3000, stagger_steps=0)
    summary = train(config, tmp_path, progress_stream=None, log=lambda _: None)
    rows = _rows(tmp_path / 'evaluation.csv')
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [int(r['step']) for r in rows] == [0, 1000, 2000, 3000]
    assert [int(r['episodes']) for r in rows] == [0, 40, 80, 120]
    assert all(int(r['eval_episodes']) == 8 for r in rows)
    assert summary.final_return == pytest.approx(
        float(rows[-1]['eval_return_mean']), abs=1e-3
    )  # CSV: 6 digits
    assert float(rows[-1]['eval_return_mean']) < 0  # speaker-listener returns are negative distances
    agent = load_execution_checkpoint(tmp_path / 'agent.npz')
    assert agent.config.method == 'liom'
    assert agent.config.latent_dim == 15
    learner = build_learner(
        config, builtin_environment('speaker_listener'), builtin_environment('speaker_listener').spaces()
    )
    load_training_checkpoint(tmp_path / 'checkpoint.npz', learner)
    for name, value in learner.model.state_dict().items():
        assert torch.equal(value, agent.state_dict()[name])


@pytest.mark.parametrize('method_name', ['fiom', 'nom_id'])
def test_a_method_that_reads_the_opponent_has_no_execution_checkpoint(tmp_path, method_name):
    train(
        _small(method=method_name, total_steps=1000),
        tmp_path,
        progress_stream=None,
        log=lambda _: None,
    )
    assert (tmp_path / 'checkpoint.npz').exists()
    assert not (tmp_path / 'agent.npz').exists()


def test_training_checkpoint_round_trip_is_bit_identical(tmp_path):
    config = _small(total_steps=1000)
    train(config, tmp_path / 'run', progress_stream=None, log=lambda _: None)
    spec = builtin_environment('speaker_listener')
    first = build_learner(config, spec, spec.spaces())
    progress = load_training_checkpoint(tmp_path / 'run' / 'checkpoint.npz', first)
    save_training_checkpoint(tmp_path / 'again.npz', config, first, progress)
    second = build_learner(_small(seed=99), spec, spec.spaces())
    assert load_training_checkpoint(tmp_path / 'again.npz', second) == progress
    original, copy = _weights(tmp_path / 'run' / 'checkpoint.npz'), _weights(tmp_path / 'again.npz')
    assert original.keys() == copy.keys()
    assert any(name.startswith('optimizer.') for name in original)
    for name in original:
        assert original[name].dtype == copy[name].dtype
        assert np.array_equal(original[name], copy[name]), name
    for a, b in zip(first.optimizer.flat, second.optimizer.flat, strict=True):
        assert torch.equal(a, b)


def test_a_checkpoint_of_another_environment_names_both_shapes(tmp_path):
    config = _small(total_steps=1000)
    train(config, tmp_path, progress_stream=None, log=lambda _: None)
    spec = builtin_environment('double_speaker_listener')
    other = build_learner(TrainConfig(env='double_speaker_listener'), spec, spec.spaces())
    listener_input = 13 + 5 + 1  # o1 + onehot(a1) + r1 of speaker-listener
    dsl_input = 18 + 10 + 1
    with pytest.raises(ArchiveError, match=rf'\(512, {listener_input}\).*\(512, {dsl_input}\)'):
        load_training_checkpoint(tmp_path / 'checkpoint.npz', other)


def test_a_model_of_another_width_refuses_the_checkpoint(tmp_path):
    train(_small(total_steps=1000), tmp_path, progress_stream=None, log=lambda _: None)
    spec = builtin_environment('speaker_listener')
    narrower = build_learner(TrainConfig(hidden_size=64), spec, spec.spaces())
    with pytest.raises(
        ArchiveError, match=r'has shape \(128, 128\) in the checkpoint but \(64, 128\) in this model'
    ):
        load_training_checkpoint(tmp_path / 'checkpoint.npz', narrower)


@pytest.mark.parametrize('replay', [{}, {'vae_replay': 0, 'vae_replay_steps': 20}])
def test_resuming_continues_exactly_like_an_uninterrupted_run(tmp_path, replay):
    straight, resumed = tmp_path / 'straight', tmp_path / 'resumed'
    # Without the stagger the evaluation points fall on every 1,000 steps, so the shorter run
    # ends exactly where the longer one checkpoints (a killed run resumes exactly in any case).
    options = {'stagger_steps': 0, **replay}
    train(_small(total_steps=4000, **options), straight, progress_stream=None, log=lambda _: None)
    train(_small(total_steps=2000, **options), resumed, progress_stream=None, log=lambda _: None)
    summary = train(_small(total_steps=4000, **options), resumed, progress_stream=None, log=lambda _: None)
    assert summary.resumed
    assert _without_timing(_rows(resumed / 'evaluation.csv')) == _without_timing(
        _rows(straight / 'evaluation.csv')
    )
    a, b = _weights(straight / 'checkpoint.npz'), _weights(resumed / 'checkpoint.npz')
    assert all(np.array_equal(a[name], b[name]) for name in a)


def test_another_configuration_in_the_same_directory_is_refused(tmp_path):
    train(_small(total_steps=1000), tmp_path, progress_stream=None, log=lambda _: None)
    with pytest.raises(ValueError, match=r'entropy_coef: 0\.01 vs 0\.001'):
        train(_small(total_steps=2000, entropy_coef=0.001), tmp_path, progress_stream=None)


def test_evaluations_without_a_checkpoint_are_refused_and_kept(tmp_path):
    train(_small(total_steps=1000), tmp_path, progress_stream=None, log=lambda _: None)
    (tmp_path / 'checkpoint.npz').unlink()
    before = (tmp_path / 'evaluation.csv').read_bytes()
    with pytest.raises(ValueError, match=r'evaluation\.csv but no checkpoint\.npz'):
        train(_small(total_steps=2000), tmp_path, progress_stream=None)
    assert (tmp_path / 'evaluation.csv').read_bytes() == before


def test_a_run_directory_another_training_holds_is_refused_and_left_as_it_was(tmp_path, capsys):
    arguments = ['--steps', '1000', '--num-envs', '4', '--eval-every-episodes', '40', '--eval-episodes', '8']
    command = ['train', *arguments, '--no-progress', '--run-dir', str(tmp_path)]
    assert main(command) == 0
    before = {path.name: path.read_bytes() for path in tmp_path.iterdir()}
    with RunDirectoryLock(tmp_path):
        assert main([*command, '--steps', '2000']) == 2
    assert f'liom train: error: {tmp_path} is in use' in capsys.readouterr().err
    assert {path.name: path.read_bytes() for path in tmp_path.iterdir()} == before
    assert main([*command, '--steps', '2000']) == 0  # released: the run continues
    assert [int(r['step']) for r in _rows(tmp_path / 'evaluation.csv')][-1] == 2000


def test_a_killed_run_resumes_from_its_checkpoint_and_continues_the_same_csv(tmp_path):
    arguments = ['--steps', '15000', '--num-envs', '4', '--eval-every-episodes', '40', '--eval-episodes', '8']
    command = [sys.executable, '-m', 'liom_trainer.cli', 'train', *arguments, '--no-progress']
    killed, straight = tmp_path / 'killed', tmp_path / 'straight'
    process = subprocess.Popen([*command, '--run-dir', str(killed)], stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (killed / 'evaluation.csv').exists() and len(_rows(killed / 'evaluation.csv')) >= 6:
            break
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    interrupted_rows = len(_rows(killed / 'evaluation.csv'))
    assert interrupted_rows >= 6
    subprocess.run([*command, '--run-dir', str(killed)], check=True, stdout=subprocess.DEVNULL)
    subprocess.run([*command, '--run-dir', str(straight)], check=True, stdout=subprocess.DEVNULL)
    rows = _rows(killed / 'evaluation.csv')
    steps = [int(r['step']) for r in rows]
    assert steps == sorted(set(steps))
    assert steps[-1] == 15000
    assert len(rows) > interrupted_rows
    assert _without_timing(rows) == _without_timing(_rows(straight / 'evaluation.csv'))


def test_train_command_rejects_bad_options_with_a_message(capsys):
    assert main(['train', '--method', 'telepathy', '--steps', '10']) == 2
    assert "unknown method 'telepathy'" in capsys.readouterr().err
    assert main(['train', '--num-envs', '0']) == 2
    assert 'num_envs must be at least 1' in capsys.readouterr().err


def test_train_help_describes_every_configuration_field(capsys):
    with pytest.raises(SystemExit):
        main(['train', '--help'])
    out = capsys.readouterr().out
    for flag in (
        '--env',
        '--method',
        '--seed',
        '--steps',
        '--entropy-coef',
        '--vae-learning-rate',
        '--no-batched',
    ):
        assert flag in out
    assert 'Adam learning rate of encoder and decoder' in out


@pytest.mark.parametrize('preset', PRESETS)
@pytest.mark.parametrize('env', ['speaker_listener', 'level_based_foraging'])
def test_a_preset_sets_its_values_and_flags_given_with_it_win(preset, env):
    parser = argparse.ArgumentParser()
    train_parser(parser)
    config = config_from_arguments(parser.parse_args(['--preset', preset, '--env', env]))
    assert config.preset == preset
    for name, value in preset_values(preset, env).items():
        assert getattr(config, name) == value, name
    unset = {f.name for f in dataclasses.fields(TrainConfig)} - set(preset_values(preset, env))
    for name in unset - {'preset', 'env'}:
        assert getattr(config, name) == getattr(TrainConfig(), name), name
    flags = command_line_options({'entropy_coef': 0.05, 'return_normalization': False, 'seed': 3})
    changed = config_from_arguments(parser.parse_args(['--preset', preset, '--env', env, *flags]))
    assert (changed.entropy_coef, changed.return_normalization, changed.seed) == (0.05, False, 3)
    assert changed.preset == preset


def test_a_stored_configuration_without_a_newer_field_reads_as_what_it_ran_with():
    stored = {k: v for k, v in TrainConfig().to_json().items() if k != 'mmd_kernel'}
    assert TrainConfig.from_json(stored).mmd_kernel == 'gaussian'  # its behaviour, not today's default
    assert TrainConfig.from_json(TrainConfig().to_json()).mmd_kernel == TrainConfig().mmd_kernel == 'imq'
    assert TrainConfig.from_json(stored).differences(TrainConfig()) == ["mmd_kernel: 'gaussian' vs 'imq'"]


def test_preset_overrides_lists_the_fields_set_over_the_preset():
    assert TrainConfig.from_preset('authors', env='level_based_foraging', seed=3).preset_overrides() == {}
    changed = TrainConfig.from_preset('paper', mmd_kernel='imq', total_steps=5, torch_threads=2)
    assert changed.preset_overrides() == {'mmd_kernel': 'imq'}


def test_the_presets_differ_where_the_docs_say():
    paper = TrainConfig.from_preset('paper')
    authors = TrainConfig.from_preset('authors')
    assert (paper.entropy_coef, paper.value_coef, paper.return_normalization) == (1e-3, 1.0, False)
    assert (authors.entropy_coef, authors.value_coef, authors.return_normalization) == (1e-2, 0.5, True)
    for foraging in ('level_based_foraging', 'level_based_foraging_full_sight'):
        authors_foraging = TrainConfig.from_preset('authors', env=foraging)
        assert (authors_foraging.entropy_coef, authors_foraging.decoder_reads_observation) == (1e-3, False)
    assert authors.decoder_reads_observation
    assert paper.decoder_reads_observation
    assert TrainConfig.from_preset('default', env='my.package:task') == TrainConfig(env='my.package:task')
    for foraging in ('level_based_foraging', 'level_based_foraging_full_sight'):
        default = TrainConfig.from_preset('default', env=foraging)
        assert dataclasses.replace(default, vae_replay=3) == TrainConfig(env=foraging)
    with pytest.raises(ValueError, match="unknown preset 'mine': use one of default, paper, authors"):
        TrainConfig.from_preset('mine')


@pytest.mark.parametrize(
    ('env', 'scale', 'replay'),
    [
        ('speaker_listener', 10.0, 0),
        ('speaker_listener_mpe', 10.0, 0),
        ('double_speaker_listener', 3.0, 1),
        ('double_speaker_listener_mpe', 3.0, 1),
    ],
)
def test_the_default_preset_scales_the_particle_encoder_input_and_replays_less(env, scale, replay):
    default = TrainConfig.from_preset('default', env=env)
    assert (default.encoder_input_scale, default.vae_replay) == (scale, replay)
    assert dataclasses.replace(default, encoder_input_scale=1.0, vae_replay=3) == TrainConfig(env=env)
    for preset in ('paper', 'authors'):  # neither the text nor the authors' code scales the input
        assert TrainConfig.from_preset(preset, env=env).encoder_input_scale == 1.0
    assert default.preset_overrides() == {}
    # A run of the earlier default (three chunks, unscaled) reads as what it differs in.
    assert TrainConfig(env=env).preset_overrides() == {'encoder_input_scale': 1.0, 'vae_replay': 3}


def test_a_method_without_an_opponent_model_lists_no_opponent_model_field_over_its_preset():
    assert set(OPPONENT_MODEL_FIELDS) <= {f.name for f in dataclasses.fields(TrainConfig)}
    earlier: dict[str, Any] = {
        'env': 'speaker_listener_mpe',
        'encoder_input_scale': 1.0,
        'vae_replay': 3,
        'mmd_weight': 3.0,
    }
    assert TrainConfig(method='nom', **earlier).preset_overrides() == {}
    assert TrainConfig(method='nom', entropy_coef=0.1, **earlier).preset_overrides() == {'entropy_coef': 0.1}
    assert TrainConfig(method='fiom', **earlier).preset_overrides() == {
        'encoder_input_scale': 1.0,
        'vae_replay': 3,
        'mmd_weight': 3.0,
    }


def test_a_run_trained_past_the_steps_asked_for_says_so_instead_of_passing_for_them(tmp_path):
    config = _small(total_steps=400)
    train(config, tmp_path, progress_stream=None, log=lambda _: None)
    said: list[str] = []
    summary = train(
        dataclasses.replace(config, total_steps=100), tmp_path, progress_stream=None, log=said.append
    )
    assert summary.progress.step >= 400
    assert said[-1].startswith(f'{tmp_path} was trained to step ')
    assert 'past the 100 asked for' in said[-1]
    assert 'choose another --run-dir for a new run' in said[-1]


def test_the_main_job_refuses_agents_trained_past_its_steps_before_doing_anything(tmp_path, capsys):
    from liom_trainer.main_job import main as main_job

    train(_small(method='nom', total_steps=400), tmp_path / 'nom', progress_stream=None, log=lambda _: None)
    assert main_job(['--steps', '200', '--runs', str(tmp_path), '--bags', str(tmp_path / 'bags')]) == 2
    error = capsys.readouterr().err
    assert f'{tmp_path / "nom"} holds a nom agent trained to ' in error
    assert 'more than the --steps 200 asked for; pass --runs DIR for new runs' in error
    assert not (tmp_path / 'liom').exists()  # nothing was trained


@pytest.mark.parametrize(('method_name', 'logged'), [('liom', True), ('fiom', True), ('nom', False)])
def test_each_evaluation_logs_the_decoders_accuracy_at_the_20th_step(tmp_path, method_name, logged):
    config = _small(method=method_name, total_steps=2000)
    train(config, tmp_path, progress_stream=None, log=lambda _: None)
    rows = _rows(tmp_path / 'evaluation.csv')
    accuracy = [float(r['eval_decoder_accuracy']) for r in rows]
    if not logged:
        assert all(np.isnan(accuracy))
        return
    assert all(0 <= a <= 1 for a in accuracy)
    # The last row is the evaluation of the checkpoint's weights: the same episodes again.
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    progress = load_training_checkpoint(tmp_path / 'checkpoint.npz', learner)
    assert learner.decoder is not None
    seed = segment_seeds(config.seed, progress.segment)[2]
    replayed = evaluate(
        build_arena(config, spec, config.eval_episodes, config.seed),
        learner.model,
        method(method_name),
        seed,
        keep_embeddings=True,
    )
    assert replayed.embeddings is not None
    share, _ = decoder_accuracy(replayed.embeddings, learner.decoder, 20, config.seed)
    assert accuracy[-1] == pytest.approx(share, abs=1e-6)


def test_a_run_from_before_the_decoders_accuracy_resumes_with_the_column_added(tmp_path):
    config = _small(total_steps=1000)
    train(config, tmp_path, progress_stream=None, log=lambda _: None)
    path = tmp_path / 'evaluation.csv'
    at = CSV_COLUMNS.index('eval_decoder_accuracy')
    with path.open(newline='') as stream:
        old = [line[:at] + line[at + 1 :] for line in csv.reader(stream)]
    with path.open('w', newline='') as stream:
        csv.writer(stream).writerows(old)
    train(dataclasses.replace(config, total_steps=2000), tmp_path, progress_stream=None, log=lambda _: None)
    rows = _rows(path)
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [int(r['step']) for r in rows] == [0, 1000, 2000]
    assert [np.isnan(float(r['eval_decoder_accuracy'])) for r in rows] == [True, True, False]
    assert [r['eval_return_mean'] for r in rows[:2]] == [
        line[CSV_COLUMNS.index('eval_return_mean')] for line in old[1:]
    ]
