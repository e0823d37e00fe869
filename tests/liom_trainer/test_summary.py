"""``liom summary``: the table of a group of seeds, from their evaluation files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from liom_trainer.cli import main
from liom_trainer.config import TrainConfig
from liom_trainer.statistics import confidence_interval
from liom_trainer.summary import summarise
from liom_trainer.training import CSV_COLUMNS


def _write_run(run, rows, preset='default', **changes):
    run.mkdir(parents=True)
    config = TrainConfig.from_preset(preset, **changes).to_json()
    (run / 'config.json').write_text(json.dumps(config))
    with (run / 'evaluation.csv').open('w', newline='') as stream:
        writer = csv.DictWriter(stream, CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({column: row.get(column, 'nan') for column in CSV_COLUMNS})


def _row(step, value, observation=0.3, entropy=1.0, share=0.0, opponent=None):
    return {
        'step': step,
        'eval_return_mean': value,
        'eval_opponent_return_mean': value if opponent is None else opponent,
        'observation_reconstruction': observation,
        'eval_entropy': entropy,
        'eval_deterministic_share': share,
    }


def test_each_seed_counts_at_the_last_step_all_seeds_reached(tmp_path, capsys):
    _write_run(
        tmp_path / 'g' / 'seed0', [_row(0, -40), _row(500, -20, 0.2, 1.2), _row(900, -10, 0.1, 0.8, 0.5)]
    )
    _write_run(tmp_path / 'g' / 'seed1', [_row(0, -40), _row(480, -30, 0.4, 1.0, 0.25)])
    summary = summarise(tmp_path / 'g')
    assert summary.seeds == 2
    assert summary.step == 480
    assert summary.per_seed == (-40.0, -30.0)  # seed 0's last row at or before step 480 is step 0
    assert summary.return_mean == pytest.approx(-35.0)
    assert summary.return_ci95 == pytest.approx(confidence_interval(np.array([-40.0, -30.0])))
    assert summary.entropy == pytest.approx(1.0)
    assert summary.deterministic_share == pytest.approx(0.125)
    assert summary.preset == 'default'
    assert main(['summary', str(tmp_path / 'g')]) == 0
    table = capsys.readouterr().out
    assert '| 2 | 480 | -35.00 +- ' in table


def test_a_window_averages_each_seeds_last_evaluations_up_to_the_common_step(tmp_path, capsys):
    _write_run(tmp_path / 'g' / 'seed0', [_row(0, -40), _row(100, -20), _row(200, -10), _row(300, -2)])
    _write_run(tmp_path / 'g' / 'seed1', [_row(0, -40), _row(100, -30), _row(200, -14)])
    summary = summarise(tmp_path / 'g', window=2)
    assert summary.step == 200
    assert summary.per_seed == (-15.0, -22.0)  # seed 0's step 300 lies past the common step
    assert summary.window == 2
    assert summarise(tmp_path / 'g', window=10).per_seed == pytest.approx((-70 / 3, -28.0))
    assert main(['summary', '--window', '2', str(tmp_path / 'g')]) == 0
    table = capsys.readouterr().out
    assert 'each seed the mean of its last 2 evaluations' in table
    assert '| -18.50 +- ' in table


def test_the_opponents_return_has_a_column_only_where_it_is_not_the_agents(tmp_path, capsys):
    for seed, theirs in enumerate((0.30, 0.20)):  # LBF: each agent's share of the food
        _write_run(
            tmp_path / 'lbf' / f'seed{seed}',
            [_row(0, 0.0), _row(100, 0.1, opponent=0.5), _row(200, 0.2, opponent=theirs)],
        )
    _write_run(tmp_path / 'sl' / 'seed0', [_row(0, -40), _row(100, -20)])  # a shared reward
    lbf = summarise(tmp_path / 'lbf', window=2)
    assert lbf.opponent_return_mean == pytest.approx(np.mean([0.40, 0.35]))
    assert lbf.opponent_return_ci95 == pytest.approx(confidence_interval(np.array([0.40, 0.35])))
    assert lbf.opponent_return_differs
    assert not summarise(tmp_path / 'sl').opponent_return_differs
    assert main(['summary', str(tmp_path / 'sl')]) == 0
    assert "opponent's return" not in capsys.readouterr().out
    assert main(['summary', '--window', '2', str(tmp_path / 'lbf'), str(tmp_path / 'sl')]) == 0
    header, rule, lbf_row, sl_row = capsys.readouterr().out.strip().splitlines()
    assert "| per seed | opponent's return | observation term |" in header
    assert rule.count('|') == header.count('|') == lbf_row.count('|') == sl_row.count('|')
    assert '| 0.150 +- 0.000 | 0.150, 0.150 | 0.38 +- 0.32 |' in lbf_row  # a zero interval: the mean's size
    assert '| -30.00 | -30.00 +- nan |' in sl_row  # the same number, where a table needs the column


@pytest.mark.parametrize(
    ('written', 'label'),
    [
        (TrainConfig.from_preset('paper').to_json(), 'paper'),
        (TrainConfig.from_preset('paper', entropy_coef=0.02).to_json(), 'paper + entropy_coef=0.02'),
        # Written before mmd_kernel existed: the kernel it ran with was the Gaussian.
        (
            {k: v for k, v in TrainConfig.from_preset('default').to_json().items() if k != 'mmd_kernel'},
            'default + mmd_kernel=gaussian',
        ),
        # Speaker-listener's earlier default: three replayed chunks, the input unscaled.
        (TrainConfig().to_json(), 'default + encoder_input_scale=1.0, vae_replay=3'),
        (TrainConfig(method='nom').to_json(), 'default'),  # the encoder fields do not change NOM
        ({'preset': 'default', 'colour': 'red'}, 'default (configuration unreadable here)'),
    ],
)
def test_the_preset_column_names_what_differs_from_the_preset_today(tmp_path, written, label):
    _write_run(tmp_path / 'g' / 'seed0', [_row(0, -40), _row(100, -20)])
    (tmp_path / 'g' / 'seed0' / 'config.json').write_text(json.dumps(written))
    assert summarise(tmp_path / 'g').preset == label


def test_finished_counts_only_the_seeds_that_reached_their_budget(tmp_path, capsys):
    _write_run(tmp_path / 'g' / 'seed0', [_row(0, -40), _row(1000, -20), _row(2000, -10)], total_steps=2000)
    _write_run(tmp_path / 'g' / 'seed1', [_row(0, -40), _row(1000, -30)], total_steps=2000)
    assert summarise(tmp_path / 'g').step == 1000
    summary = summarise(tmp_path / 'g', finished=True)
    assert (summary.seeds, summary.step, summary.per_seed) == (1, 2000, (-10.0,))
    assert main(['summary', '--finished', str(tmp_path / 'g')]) == 0
    assert '| 1 | 2,000 | -10.00 +- nan |' in capsys.readouterr().out
    _write_run(tmp_path / 'h' / 'seed0', [_row(0, -40), _row(1000, -30)], total_steps=2000)
    with pytest.raises(ValueError, match=r'no seed\*/evaluation\.csv that reached its budget'):
        summarise(tmp_path / 'h', finished=True)
    assert main(['summary', '--finished', str(tmp_path / 'g'), str(tmp_path / 'h')]) == 0
    out, err = capsys.readouterr()
    assert f'{tmp_path / "h"} has no seed at its budget yet; left out' in err
    assert str(tmp_path / 'h') not in out
    assert main(['summary', '--finished', str(tmp_path / 'h')]) == 2
    assert 'no group has a seed that reached its budget' in capsys.readouterr().err


def test_a_window_below_one_is_refused(tmp_path):
    _write_run(tmp_path / 'g' / 'seed0', [_row(0, -40), _row(100, -20)])
    with pytest.raises(ValueError, match='the evaluation window must be at least 1, got 0'):
        summarise(tmp_path / 'g', window=0)


def test_a_group_without_evaluations_is_refused(tmp_path, capsys):
    _write_run(tmp_path / 'g' / 'seed0', [_row(0, -40)])
    with pytest.raises(ValueError, match=r'no seed\*/evaluation\.csv with an evaluation after step 0'):
        summarise(tmp_path / 'g')
    assert main(['summary', str(tmp_path / 'empty')]) == 2
    assert 'liom summary: error:' in capsys.readouterr().err


def test_per_seed_rows_are_each_runs_last_evaluation_with_collapse_flagged(tmp_path, capsys):
    _write_run(tmp_path / 'g' / 'seed0', [_row(0, -40), _row(900, -10, 0.1, 0.8, 0.02)])
    _write_run(tmp_path / 'g' / 'seed1', [_row(0, -40), _row(480, -60, 0.4, 0.01, 0.97)])
    assert main(['summary', '--per-seed', str(tmp_path / 'g')]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f'| {tmp_path}/g/seed')]
    assert len(rows) == 2
    assert rows[0].endswith('| 900 | -10.00 +- nan | 0.800 | 0.020 | no |')
    assert rows[1].endswith('| 480 | -60.00 +- nan | 0.010 | 0.970 | yes |')


def test_the_summary_writes_each_groups_return_as_a_csv_row_and_a_chart(tmp_path, capsys):
    for group, offset in (('liom', 0.0), ('nom', -5.0)):
        for seed in range(3):
            ids = {'opponent_ids': (0, 1)} if group == 'nom' else {}
            _write_run(
                tmp_path / group / f'seed{seed}',
                [_row(0, -40), _row(1000, -20.0 + offset + seed)],
                env='double_speaker_listener_mpe',
                method=group,
                **ids,
            )
    out = tmp_path / 'figures' / 'fig6'
    assert main(['summary', str(tmp_path / 'liom'), str(tmp_path / 'nom'), '--out', str(out)]) == 0
    assert f'wrote {out}.png' in capsys.readouterr().out
    with out.with_suffix('.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [Path(r['group']).name for r in rows] == ['liom', 'nom']
    assert [float(r['return_mean']) for r in rows] == pytest.approx([-19.0, -24.0])
    assert rows[1]['per_seed'] == '-25 -24 -23'
    assert [(r['environment'], r['method'], r['opponent_ids']) for r in rows] == [
        ('double_speaker_listener_mpe', 'liom', 'all'),
        ('double_speaker_listener_mpe', 'nom', '0 1'),
    ]
    assert [summarise(tmp_path / group).label for group in ('liom', 'nom')] == ['liom', 'nom, 2 opponents']
    assert out.with_suffix('.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
