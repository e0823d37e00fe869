"""The result commands: curves over seeds, and the training-throughput benchmark."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest

from liom_trainer.benchmark import TARGETS, Throughput, measure_training, missed_targets, training_parts
from liom_trainer.cli import main
from liom_trainer.config import TrainConfig
from liom_trainer.curves import format_steps, load_curves, method_directories
from liom_trainer.statistics import t_quantile_975
from liom_trainer.training import CSV_COLUMNS


def _fake_run(root: Path, method: str, seed: int, returns: list[float]) -> None:
    """A run directory's evaluation.csv with given returns (what `liom train` writes)."""
    directory = root / method / f'seed{seed}'
    directory.mkdir(parents=True)
    with (directory / 'evaluation.csv').open('w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(CSV_COLUMNS)
        for k, value in enumerate(returns):
            row = dict.fromkeys(CSV_COLUMNS, '0')
            row.update(step=str(1000 * k), eval_return_mean=str(value), wall_time_s=str(10.0 * k))
            writer.writerow([row[c] for c in CSV_COLUMNS])


def test_curves_average_seeds_with_a_student_t_interval(tmp_path, capsys):
    returns = {0: [-30.0, -20.0], 1: [-28.0, -16.0], 2: [-26.0, -18.0]}
    for seed, values in returns.items():
        _fake_run(tmp_path / 'runs', 'liom', seed, values)
        _fake_run(tmp_path / 'runs', 'nom', seed, [v - 5 for v in values])
    out = tmp_path / 'results' / 'sl'
    assert (
        main(['curves', '--runs', str(tmp_path / 'runs'), '--method', 'liom', 'nom', '--out', str(out)]) == 0
    )
    assert out.with_suffix('.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    with out.with_suffix('.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    final = next(r for r in rows if r['method'] == 'liom' and r['step'] == '1000')
    finals = np.array([-20.0, -16.0, -18.0])
    half = t_quantile_975(2) * finals.std(ddof=1) / np.sqrt(3)
    assert float(final['mean_return']) == pytest.approx(-18.0)
    assert float(final['ci95_high']) - float(final['ci95_low']) == pytest.approx(2 * half, abs=1e-3)
    assert '| liom | 3 | 1,000 | -18.00 +- ' in capsys.readouterr().out


def test_a_seed_ahead_of_the_others_is_drawn_to_its_end_and_the_mean_to_the_shortest(tmp_path):
    _fake_run(tmp_path / 'runs', 'liom', 0, [-30.0, -20.0, -10.0, -5.0])  # steps 0 to 3000
    _fake_run(tmp_path / 'runs', 'liom', 1, [-28.0, -16.0])  # still training: to 1000
    (curve,) = load_curves({'liom': tmp_path / 'runs' / 'liom'})
    np.testing.assert_array_equal(curve.step, [0, 1000])
    (first_step, first_returns), (second_step, _) = curve.seed_runs
    np.testing.assert_array_equal(first_step, [0, 1000, 2000, 3000])
    np.testing.assert_allclose(first_returns, [-30.0, -20.0, -10.0, -5.0])
    np.testing.assert_array_equal(second_step, [0, 1000])
    out = tmp_path / 'sl'
    assert main(['curves', '--runs', str(tmp_path / 'runs'), '--out', str(out)]) == 0
    assert 'LIOM: mean of 2 seeds, 95% CI (to 1k, the shortest seed)' in out.with_suffix('.svg').read_text()


def test_curves_refuse_missing_methods(tmp_path):
    _fake_run(tmp_path, 'liom', 0, [-1.0, -2.0])
    with pytest.raises(ValueError, match="no runs of 'fiom'"):
        load_curves({'fiom': tmp_path / 'fiom'})


def test_curves_without_methods_draw_those_with_runs_as_png_and_svg(tmp_path, capsys):
    _fake_run(tmp_path / 'runs', 'nom', 0, [-3.0, -2.0])
    _fake_run(tmp_path / 'runs', 'liom', 0, [-2.0, -1.0])
    out = tmp_path / 'sl'
    assert main(['curves', '--runs', str(tmp_path / 'runs'), '--out', str(out)]) == 0
    with out.with_suffix('.csv').open(newline='') as stream:
        assert [r['method'] for r in csv.DictReader(stream)] == ['liom', 'liom', 'nom', 'nom']
    assert out.with_suffix('.svg').read_text().lstrip().startswith('<?xml')
    assert 'LIOM: one seed' in out.with_suffix('.svg').read_text()  # no interval to name
    printed = capsys.readouterr().out
    assert 'sl.svg' in printed
    assert '| liom | 1 | 1,000 | -1.00 (one seed: no CI) | 10 |' in printed
    assert 'nan' not in printed


def test_the_same_runs_draw_the_same_svg(tmp_path):
    _fake_run(tmp_path / 'runs', 'liom', 0, [-2.0, -1.0])
    drawn = []
    for name in ('first', 'second'):
        assert main(['curves', '--runs', str(tmp_path / 'runs'), '--out', str(tmp_path / name)]) == 0
        drawn.append((tmp_path / name).with_suffix('.svg').read_bytes())
    assert drawn[0] == drawn[1]
    assert b'<dc:date>' not in drawn[0]


def test_curves_of_a_folder_without_runs_say_so(tmp_path, capsys):
    assert main(['curves', '--runs', str(tmp_path), '--out', str(tmp_path / 'x')]) == 2
    assert f'no runs under {tmp_path}' in capsys.readouterr().err


def test_a_method_read_from_its_own_directory_is_drawn_under_its_name(tmp_path, capsys):
    _fake_run(tmp_path / 'grid', 'liom_scaled', 0, [-3.0, -1.0])
    _fake_run(tmp_path / 'grid', 'liom_scaled', 1, [-3.0, -2.0])
    _fake_run(tmp_path / 'earlier', 'nom', 0, [-4.0, -4.0])
    out = tmp_path / 'sl'
    given = [f'liom={tmp_path / "grid" / "liom_scaled"}', 'nom']
    assert main(['curves', '--runs', str(tmp_path / 'earlier'), '--method', *given, '--out', str(out)]) == 0
    with out.with_suffix('.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [(r['method'], r['seeds']) for r in rows] == [
        ('liom', '2'),
        ('liom', '2'),
        ('nom', '1'),
        ('nom', '1'),
    ]
    assert float(rows[1]['mean_return']) == pytest.approx(-1.5)
    assert '| nom | 1 | 1,000 | -4.00' in capsys.readouterr().out


@pytest.mark.parametrize(
    ('methods', 'error'),
    [
        (['liom'], "method 'liom' has no directory: give --runs or liom=DIR"),
        (['liom=a', 'liom=b'], "method 'liom' is given twice"),
        (['=a'], "bad method '=a'"),
        (['liom='], "bad method 'liom='"),
    ],
)
def test_a_method_without_a_directory_is_refused_by_name(methods, error):
    with pytest.raises(ValueError, match=re.escape(error)):
        method_directories(None, methods)


@pytest.mark.parametrize(
    ('steps', 'label'),
    [(10_000_000, '10M'), (2_500_000, '2.5M'), (250_000, '250k'), (800, '800'), (0, '0')],
)
def test_step_counts_are_written_in_one_unit_style(steps, label):
    assert format_steps(steps) == label


def test_seeds_evaluated_at_other_steps_are_interpolated_onto_one_grid(tmp_path):
    _fake_run(tmp_path, 'liom', 0, [-10.0, -20.0, -30.0])  # steps 0, 1000, 2000
    directory = tmp_path / 'liom' / 'seed1'
    directory.mkdir()
    (directory / 'evaluation.csv').write_text(
        (tmp_path / 'liom' / 'seed0' / 'evaluation.csv').read_text().replace('\n1000,', '\n1500,')
    )  # seed 1 evaluated at 0, 1500, 2000 with the same returns
    (curve,) = load_curves({'liom': tmp_path / 'liom'})
    np.testing.assert_array_equal(curve.step, [0, 1000, 2000])
    np.testing.assert_allclose(curve.returns[0], [-10.0, -20.0, -30.0])
    np.testing.assert_allclose(curve.returns[1], [-10.0, -10.0 - 10.0 * 1000 / 1500, -30.0])


ROW = re.compile(
    r'^\| (\w+) \| (\w+) \| (batched|PettingZoo) \| (\w+) \| ([\d,]+) \| ([\d,]+) \|$', re.MULTILINE
)


def test_benchmark_measures_each_method_and_the_pettingzoo_path_in_its_own_process(capsys):
    code = main(
        [
            'benchmark',
            '--env',
            'speaker_listener',
            '--method',
            'liom',
            'nom',
            '--seconds',
            '0.3',
            '--no-target',
        ]
    )
    out = capsys.readouterr().out
    assert 'each row its own process (3 rows)' in out  # the plan, announced before the first row
    rows = ROW.findall(out)
    assert [(env, m, source, preset) for env, m, source, preset, *_ in rows] == [
        ('speaker_listener', 'liom', 'batched', 'default'),
        ('speaker_listener', 'nom', 'batched', 'default'),
        ('speaker_listener', 'liom', 'PettingZoo', 'default'),
    ]
    rates = {(m, source): float(rate.replace(',', '')) for _, m, source, _, rate, _ in rows}
    assert all(rate > 0 for rate in rates.values())
    assert all(int(memory.replace(',', '')) > 50 for *_, memory in rows)  # MiB: torch alone is more
    ratio = rates[('liom', 'batched')] / rates[('liom', 'PettingZoo')]
    reported = float(re.search(r'LIOM batched / PettingZoo = ([\d.]+)x', out).group(1))  # type: ignore[union-attr]
    assert reported == pytest.approx(ratio, abs=0.06)
    assert code == 0


@pytest.mark.parametrize(
    ('target', 'flags', 'code', 'verdict'),
    [
        (1e12, [], 1, 'targets missed'),
        (1e12, ['--no-target'], 0, 'targets missed'),  # reported, not failed
        (1.0, [], 0, 'targets met'),
    ],
)
def test_benchmark_judges_the_measured_rate_against_the_target(
    target, flags, code, verdict, capsys, monkeypatch
):
    # The target is set out of any machine's reach, or within every machine's, so that the
    # verdict does not depend on how fast this one is today.
    monkeypatch.setitem(TARGETS, 'speaker_listener', target)
    argv = [
        'benchmark',
        '--env',
        'speaker_listener',
        '--method',
        'liom',
        '--seconds',
        '0.2',
        '--no-pettingzoo',
    ]
    assert main([*argv, *flags]) == code
    out = capsys.readouterr().out
    assert out.splitlines()[-1] == verdict
    assert ('below target: speaker_listener LIOM at preset default' in out) == (verdict == 'targets missed')


def test_a_reference_preset_is_measured_after_each_row_and_only_the_preset_is_judged(capsys, monkeypatch):
    monkeypatch.setitem(TARGETS, 'speaker_listener', 1.0)  # met by the measured rows, whatever their speed
    argv = ['benchmark', '--env', 'speaker_listener', '--method', 'liom', 'nom', '--seconds', '0.2']
    assert main([*argv, '--no-pettingzoo', '--reference', 'paper']) == 0
    out = capsys.readouterr().out
    assert 'preset default, reference preset paper' in out
    rows = ROW.findall(out)
    assert [(m, preset) for _, m, _, preset, *_ in rows] == [
        ('liom', 'default'),
        ('liom', 'paper'),
        ('nom', 'default'),
        ('nom', 'paper'),
    ]
    rates = {(m, preset): float(rate.replace(',', '')) for _, m, _, preset, rate, _ in rows}
    for name in ('liom', 'nom'):
        shown = re.search(rf'{name.upper()} default / paper = ([\d.]+)x', out)
        assert shown is not None, out
        assert float(shown.group(1)) == pytest.approx(
            rates[(name, 'default')] / rates[(name, 'paper')], abs=0.006
        )
    assert out.splitlines()[-1] == 'targets met'


def _throughput(
    env: str, method_name: str, batched: bool, rate: float, preset: str = 'default'
) -> Throughput:
    return Throughput(env, method_name, batched, rate, 100.0, 0.5, 0.5, preset)


def test_only_batched_liom_rows_are_judged_against_the_targets():
    slow = 0.5 * TARGETS['speaker_listener']
    rows = [
        _throughput('speaker_listener', 'nom', True, slow),
        _throughput('speaker_listener', 'liom', False, slow),  # PettingZoo: the reference path
        _throughput('speaker_listener', 'liom', True, slow),
        _throughput('level_based_foraging', 'liom', True, 2 * TARGETS['level_based_foraging']),
    ]
    assert missed_targets(rows, 'default') == [
        f'below target: speaker_listener LIOM at preset default {slow:,.0f} steps/s < '
        f'{TARGETS["speaker_listener"]:,.0f}'
    ]
    assert missed_targets(rows[3:], 'default') == []
    # A reference row (--reference) is measured for the ratio, not judged.
    assert (
        missed_targets([*rows[3:], _throughput('speaker_listener', 'liom', True, slow, 'paper')], 'default')
        == []
    )
    assert missed_targets(rows[:2], 'default') is None
    assert missed_targets([_throughput('my_task', 'liom', True, 1.0)], 'default') is None


@pytest.mark.parametrize(
    ('flags', 'message'),
    [
        (['--env', 'speaker_listner'], "unknown environment 'speaker_listner'"),
        (['--method', 'telepathy'], "unknown method 'telepathy'"),
        (['--reference', 'default'], '--reference default is the measured preset itself'),
    ],
)
def test_a_misspelt_benchmark_row_is_named_before_anything_runs(flags, message, capsys):
    assert main(['benchmark', *flags, '--seconds', '1']) == 2
    assert message in capsys.readouterr().err


def test_an_unknown_benchmark_preset_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit, match='2'):
        main(['benchmark', '--preset', 'fastest'])
    assert "argument --preset: invalid choice: 'fastest'" in capsys.readouterr().err


def test_a_measurement_splits_its_time_between_acting_and_updates_and_takes_overrides():
    default = measure_training('speaker_listener', 'liom', batched=True, seconds=0.5)
    no_replay = measure_training(
        'speaker_listener', 'liom', batched=True, seconds=0.5, overrides={'vae_replay': 0}
    )
    for t in (default, no_replay):
        assert t.collect_seconds > 0
        assert t.update_seconds > 0
    with pytest.raises(TypeError, match='no_such_field'):
        measure_training(
            'speaker_listener', 'liom', batched=True, seconds=0.1, overrides={'no_such_field': 1}
        )


@pytest.mark.parametrize('preset', ['default', 'paper', 'authors'])
def test_a_measurement_trains_the_preset_it_is_given_with_overrides_over_it(preset):
    learner, _ = training_parts(
        'speaker_listener', 'liom', batched=True, overrides={'seed': 3}, preset=preset
    )
    expected = TrainConfig.from_preset(preset, env='speaker_listener', method='liom', seed=3)
    assert learner.config.preset == preset
    assert learner.config.differences(expected) == []


def _set_column(path: Path, column: str, values: list[str]) -> None:
    """Give ``column`` of a run's evaluation.csv one value per row."""
    with path.open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    for row, value in zip(rows, values, strict=True):
        row[column] = value
    with path.open('w', newline='') as stream:
        writer = csv.DictWriter(stream, CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def test_curves_draw_another_logged_column_and_refuse_one_not_logged(tmp_path, capsys):
    runs = tmp_path / 'runs'
    for seed, accuracy in ((0, ['0.2', '0.6']), (1, ['0.4', '0.8'])):
        _fake_run(runs, 'liom', seed, [-30.0, -20.0])
        _set_column(runs / 'liom' / f'seed{seed}' / 'evaluation.csv', 'eval_decoder_accuracy', accuracy)
    _fake_run(runs, 'nom', 0, [-30.0, -25.0])
    _set_column(runs / 'nom' / 'seed0' / 'evaluation.csv', 'eval_decoder_accuracy', ['nan', 'nan'])
    out = str(tmp_path / 'fig5')

    def curves(method: str, column: str) -> int:
        return main(['curves', '--runs', str(runs), '--method', method, '--column', column, '--out', out])

    assert curves('liom', 'eval_decoder_accuracy') == 0
    with (tmp_path / 'fig5.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [float(r['mean_eval_decoder_accuracy']) for r in rows] == pytest.approx([0.3, 0.7])
    assert '| final eval_decoder_accuracy (mean +- 95% CI) |' in capsys.readouterr().out
    assert curves('nom', 'eval_decoder_accuracy') == 2
    assert "'eval_decoder_accuracy' is not logged (NaN in every row)" in capsys.readouterr().err
    assert curves('liom', 'eval_nothing') == 2
    assert "has no column 'eval_nothing'" in capsys.readouterr().err
