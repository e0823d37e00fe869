"""TensorBoard logs: ``liom train --tensorboard`` mirrors evaluation.csv and projects the last evaluation.

Event files are read back with TensorBoard's own reader (``EventAccumulator``), which applies the
purge step of a resumed run as the TensorBoard app does.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from liom_trainer.cli import main
from liom_trainer.tensorboard_log import EMBEDDING_TAG, TensorBoardLog, scalar_tag
from liom_trainer.training import CSV_COLUMNS

# Speaker-listener with 4 copies: one evaluation per 1,000 steps, of 8 episodes of 25 steps.
TINY = ['--num-envs', '4', '--eval-every-episodes', '40', '--eval-episodes', '8', '--no-progress']
EPISODES, HORIZON = 8, 25


def train(run_dir: Path, board: Path, steps: int) -> int:
    return main(
        ['train', '--steps', str(steps), *TINY, '--run-dir', str(run_dir), '--tensorboard', str(board)]
    )


def csv_rows(run_dir: Path) -> list[dict[str, float]]:
    with (run_dir / 'evaluation.csv').open(newline='') as stream:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(stream)]


def scalars(board: Path) -> dict[str, list[tuple[int, float]]]:
    events = EventAccumulator(str(board))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()['scalars']}


def assert_mirrors_the_csv(board: Path, run_dir: Path) -> None:
    logged, rows = scalars(board), csv_rows(run_dir)
    # A figure NaN in every row (NOM's decoder accuracy) has nothing to log, so no tag.
    figures = [
        column
        for column in CSV_COLUMNS
        if column != 'step' and not all(math.isnan(row[column]) for row in rows)
    ]
    assert sorted(logged) == sorted(scalar_tag(column) for column in figures)
    for column in figures:
        expected = [(int(row['step']), row[column]) for row in rows if not math.isnan(row[column])]
        got = logged[scalar_tag(column)]
        assert [step for step, _ in got] == [step for step, _ in expected], column
        # The CSV keeps 6 significant digits, the event file float32.
        np.testing.assert_allclose([v for _, v in got], [v for _, v in expected], rtol=1e-5, err_msg=column)


def read_projector(board: Path) -> tuple[str, np.ndarray, list[dict[str, str]]]:
    config = (board / 'projector_config.pbtxt').read_text()
    (folder,) = [line.split('"')[1] for line in config.splitlines() if 'tensor_path' in line]
    tensors = np.loadtxt(board / folder, delimiter='\t', ndmin=2)
    with (board / folder).with_name('metadata.tsv').open(newline='') as stream:
        labels = list(csv.DictReader(stream, delimiter='\t'))
    return config, tensors, labels


def test_liom_train_logs_every_csv_row_and_the_last_evaluations_embeddings(tmp_path):
    run_dir, board = tmp_path / 'run', tmp_path / 'board'
    assert train(run_dir, board, 2000) == 0
    rows = csv_rows(run_dir)
    assert [int(row['step']) for row in rows] == [0, 1000, 2000]
    assert_mirrors_the_csv(board, run_dir)
    assert 'tensorboard' not in json.loads((run_dir / 'config.json').read_text())  # an output, not a setting
    config, tensors, labels = read_projector(board)
    assert f'tensor_name: "{EMBEDDING_TAG}:' in config
    assert tensors.shape == (EPISODES * HORIZON, 15)  # every state of the evaluation, latent size 15
    assert len(labels) == len(tensors)
    assert sorted({int(label['episode']) for label in labels}) == list(range(EPISODES))
    assert sorted(int(label['step']) for label in labels if label['episode'] == '0') == list(range(HORIZON))
    assert {int(label['opponent']) for label in labels} <= set(range(10))
    # The projected evaluation is the last row's: its episodes' mean return is the row's.
    returns = {label['episode']: float(label['episode_return']) for label in labels}
    assert np.mean(list(returns.values())) == pytest.approx(rows[-1]['eval_return_mean'], rel=1e-4)


def test_a_resumed_run_logs_each_step_once(tmp_path):
    run_dir, board = tmp_path / 'run', tmp_path / 'board'
    assert train(run_dir, board, 1000) == 0
    assert train(run_dir, board, 3000) == 0
    assert len(list(board.glob('events.out.tfevents.*'))) == 2
    assert [int(row['step']) for row in csv_rows(run_dir)] == [0, 1000, 2000, 3000]
    assert_mirrors_the_csv(board, run_dir)
    # A finished run given a new directory fills it from its CSV.
    assert train(run_dir, tmp_path / 'later', 3000) == 0
    assert_mirrors_the_csv(tmp_path / 'later', run_dir)
    _, tensors, _ = read_projector(tmp_path / 'later')
    assert len(tensors) == EPISODES * HORIZON


def test_a_method_without_an_encoder_logs_scalars_and_no_projector(tmp_path):
    run_dir, board = tmp_path / 'run', tmp_path / 'board'
    assert (
        main(
            [
                'train',
                '--method',
                'nom',
                '--steps',
                '1000',
                *TINY,
                '--run-dir',
                str(run_dir),
                '--tensorboard',
                str(board),
            ]
        )
        == 0
    )
    assert_mirrors_the_csv(board, run_dir)
    assert not (board / 'projector_config.pbtxt').exists()


def test_a_file_in_place_of_the_directory_is_named(tmp_path, capsys):
    taken = tmp_path / 'taken'
    taken.write_text('')
    assert train(tmp_path / 'run', taken, 1000) == 2
    assert f'liom train: error: TensorBoard log directory {taken} is a file' in capsys.readouterr().err


@pytest.mark.parametrize(
    ('column', 'tag'),
    [
        ('eval_return_mean', 'evaluation/return_mean'),
        ('eval_entropy', 'evaluation/entropy'),
        ('entropy', 'update/entropy'),
        ('vae_loss', 'update/vae_loss'),
        ('train_return_mean', 'training/return_mean'),
        ('steps_per_second', 'progress/steps_per_second'),
        ('policy_lag_mean', 'progress/policy_lag_mean'),
    ],
)
def test_each_figure_has_its_group(column, tag):
    assert scalar_tag(column) == tag


def test_metadata_that_does_not_label_every_row_is_refused(tmp_path):
    log = TensorBoardLog(tmp_path)
    try:
        with pytest.raises(ValueError, match=r"metadata columns \{'opponent': \(2,\)\} do not label 3 rows"):
            log.add_embedding(0, np.zeros((3, 4), np.float32), {'opponent': np.array([1, 2])})
    finally:
        log.close()
