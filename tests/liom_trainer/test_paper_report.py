"""``liom report``: the analyses' table of results/paper.md, computed from the analyses' CSVs."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from liom_trainer.cli import main
from liom_trainer.paper_report import BEGIN, END, estimate, render_report, replace_block
from liom_trainer.statistics import confidence_interval, format_estimate
from liom_trainer.summary import GroupSummary, write_summary

REPO = Path(__file__).resolve().parents[2]


def _write(path: Path, header: list[str], rows: list[list[object]]) -> None:
    with path.open('w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows(rows)


def _row(report: str, analysis: str, task: str) -> str:
    found = [line for line in report.splitlines() if line.startswith(f'| {analysis} | {task} |')]
    assert len(found) == 1, report
    return found[0]


def _group(method: str, per_seed: list[float], opponent_ids: str = 'all') -> GroupSummary:
    values = np.array(per_seed)
    ci = float(confidence_interval(values)) if len(values) > 1 else float('nan')
    return GroupSummary(
        name=f'results/ablations/grid/{method}_{opponent_ids.replace(" ", "")}',
        seeds=len(values),
        step=10_000_000,
        return_mean=float(values.mean()),
        return_ci95=ci,
        observation_term=0.1,
        entropy=1.0,
        deterministic_share=0.0,
        preset='default',
        per_seed=tuple(per_seed),
        window=40,
        environment='double_speaker_listener_mpe',
        method=method,
        opponent_ids=opponent_ids,
    )


def test_an_estimate_counts_its_seeds_and_labels_fewer_than_five_a_lead():
    assert (
        estimate([1.0, 2.0, 3.0, 4.0, 5.0])
        == f'{format_estimate(3.0, 2.776 * np.std([1, 2, 3, 4, 5], ddof=1) / np.sqrt(5))} (5 seeds)'
    )
    assert estimate([1.0, 2.0]).endswith('(2 seeds: a lead)')
    assert estimate([-15.1234]) == '-15.12 (one seed: a lead)'


def test_every_analysis_without_its_csv_names_what_makes_it(tmp_path):
    report = render_report(tmp_path)
    assert 'not yet: `speaker_listener_mpe_liom_embeddings_probe.csv` is made by' in _row(
        report, 'Fig 3', 'speaker-listener'
    )
    assert '`results/ablations/lbf_encoder_inputs.grid`' in _row(report, 'Fig 6', 'foraging')
    assert '`results/ablations/dsl_opponent_count.grid`' in _row(report, 'Fig 7', 'double speaker-listener')
    rows = [line for line in report.splitlines() if line.startswith('| ') and 'analysis | task' not in line]
    assert len(rows) == 22  # 7 analyses for each of 3 tasks, Fig 7 for one
    assert '||' not in report.replace('|---|', '')  # a cell's own bars would break the table


def test_the_probe_convergence_and_held_out_rows_are_computed_from_their_csvs(tmp_path):
    env = 'speaker_listener_mpe'
    private = [0.99, 0.98, 1.0, 0.97, 0.99]
    _write(
        tmp_path / f'{env}_liom_embeddings_probe.csv',
        ['seed', 'label', 'held_out_accuracy', 'chance', 'classes', 'held_out_rows'],
        [[s, 'private', a, 0.34, 3, 300] for s, a in enumerate(private)]
        + [[s, 'opponent_id', 0.2, 0.12, 10, 300] for s in range(5)],
    )
    distances = [[4.0 - 0.1 * t - 0.01 * s for s in range(3)] for t in range(25)]
    _write(
        tmp_path / f'{env}_liom_convergence.csv',
        ['step', 'seeds', 'mean', 'ci95_low', 'ci95_high', 'seed0', 'seed1', 'seed2'],
        [[t + 1, 3, np.mean(d), np.mean(d) - 0.5, np.mean(d) + 0.5, *d] for t, d in enumerate(distances)],
    )
    rows = []
    for seed in range(5):
        rows += [
            ['liom', seed, 'training', 1000, -7.0 - 0.1 * seed, 1.0],
            ['liom', seed, 'held_out', 1000, -7.2, 1.0],
        ]
        rows += [
            ['nom', seed, 'training', 1000, -15.0 + 0.1 * seed, 'nan'],
            ['nom', seed, 'held_out', 1000, -16 - 0.1 * seed, 'nan'],
        ]
    _write(
        tmp_path / f'{env}_held_out.csv',
        ['method', 'seed', 'opponent_set', 'episodes', 'return_mean', 'decoder_accuracy'],
        rows,
    )
    report = render_report(tmp_path)
    assert f'the private colour {estimate(private)}, chance 0.34' in _row(report, 'Fig 3', 'speaker-listener')
    convergence = _row(report, 'Fig 4', 'speaker-listener')
    assert 't=1: 3.99 +- 0.50' in convergence
    assert 't=24: 1.69 +- 0.50' in convergence
    assert '58% below t=1; 3 seeds: a lead' in convergence
    held_out = _row(report, 'held-out opponents', 'speaker-listener')
    assert (
        f'LIOM {estimate([-7.0, -7.1, -7.2, -7.3, -7.4])} seen, {estimate([-7.2] * 5)} held out' in held_out
    )
    assert "LIOM's advantage over NOM held out (LIOM - CI > NOM + CI): yes" in held_out


@pytest.mark.parametrize(('shift', 'verdict'), [(0.0, 'not significantly altered'), (-0.5, 'altered')])
def test_table_1_pairs_the_decoder_with_the_policy_on_the_same_episodes(tmp_path, shift, verdict):
    policy = [-12.0, -12.5, -13.0, -12.2, -12.8]
    noise = [0.02, -0.01, 0.03, -0.02, 0.0]
    decoder = [p + shift + n for p, n in zip(policy, noise, strict=True)]
    rows = [
        ['liom', s, 10_000_000, 0.41, '0.41 1.0', 5000, 5000, d, p]
        for s, (d, p) in enumerate(zip(decoder, policy, strict=True))
    ]
    rows += [['fiom', s, 10_000_000, 0.42, '0.42 1.0', 5000, 5000, -11.0, -11.0] for s in range(2)]
    header = ['method', 'seed', 'trained_steps', 'action_accuracy', 'accuracy_per_component', 'states_scored']
    header += ['episodes', 'opponent_return_decoder', 'opponent_return_policy']
    _write(tmp_path / 'double_speaker_listener_mpe_decoder.csv', header, rows)
    report = render_report(tmp_path)
    table = _row(report, 'Table 1', 'double speaker-listener')
    assert table.endswith(f': {verdict} |')
    assert f'decoder {estimate(decoder)}, policy {estimate(policy)} (5,000 episodes a seed)' in table
    accuracy = _row(report, 'Fig 5, at 10M', 'double speaker-listener')
    assert f'LIOM {estimate([0.41] * 5)}, FIOM {estimate([0.42, 0.42])}' in accuracy


def test_fig_5_over_training_reads_each_method_at_1m_and_at_its_last_step(tmp_path):
    header = ['method', 'step', 'seeds', 'mean_eval_decoder_accuracy', 'ci95_low', 'ci95_high']
    rows: list[list[object]] = [
        ['liom', step, 2, mean, mean - 0.05, mean + 0.05]
        for step, mean in ((0, 0.1), (800_000, 0.5), (1_100_000, 0.6), (3_000_000, 0.9))
    ]
    rows += [['fiom', 0, 1, 0.2, 'nan', 'nan'], ['fiom', 1_000_000, 1, 0.7, 'nan', 'nan']]
    _write(tmp_path / 'dsl_decoder_curve.csv', header, rows)
    row = _row(render_report(tmp_path), 'Fig 5, over training', 'double speaker-listener')
    # The nearest evaluation to 1M; a method of one seed has no interval and says so.
    assert 'LIOM 0.600 +- 0.050 at 1.1M, 0.900 +- 0.050 at 3M (2 seeds: a lead)' in row
    assert 'FIOM 0.700 at 1M, 0.700 at 1M (one seed: a lead)' in row
    assert 'nan' not in row


def test_fig_6_sets_each_input_variant_beside_full_liom(tmp_path):
    groups = [
        _group('liom', [-12.5, -12.7, -12.6]),
        _group('liom_obs_act', [-15.4, -15.5, -15.6]),
        _group('liom_obs_rew', [-12.4, -12.8, -12.6]),
        _group('liom_act_rew', [-14.0]),
    ]
    write_summary(groups, tmp_path / 'dsl_encoder_inputs', 'Fig 6')
    row = _row(render_report(tmp_path), 'Fig 6', 'double speaker-listener')
    assert f'full {estimate([-12.5, -12.7, -12.6])}; (obs, act) {estimate([-15.4, -15.5, -15.6])}' in row
    assert 'against full LIOM: (obs, act) below, (obs, rew) level, (act, rew) undecided (one seed)' in row


def test_fig_6_with_full_liom_alone_says_no_variant_has_finished(tmp_path):
    write_summary([_group('liom', [0.23, 0.24, 0.22])], tmp_path / 'lbf_encoder_inputs', 'Fig 6')
    row = _row(render_report(tmp_path), 'Fig 6', 'foraging')
    assert row.endswith(
        f'full {estimate([0.23, 0.24, 0.22])}; no ablated variant has a seed at its budget yet |'
    )


def test_fig_7_lists_each_number_of_opponents_with_all_of_them_last(tmp_path):
    groups = [_group('liom', [-12.0, -12.2, -12.1]), _group('nom', [-15.0, -15.2, -15.1])]
    groups += [
        _group(m, [-9.0 - k, -9.1 - k, -9.2 - k], ids)
        for k, ids in ((0, '0'), (1, '0 1'))
        for m in ('nom', 'liom')
    ]
    write_summary(groups, tmp_path / 'dsl_opponent_count', 'Fig 7')
    row = _row(render_report(tmp_path), 'Fig 7', 'double speaker-listener')
    lines = row.split(' | ')[-1].removesuffix(' |').split('<br>')
    assert [line.split(':')[0] for line in lines] == ['k = 1', 'k = 2', 'k = all']
    same = estimate([-10.0, -10.1, -10.2])
    assert lines[1] == f'k = 2: LIOM {same}, NOM {same} (LIOM against NOM: level)'
    assert lines[2].endswith('(LIOM against NOM: above)')


def test_the_block_between_the_markers_is_replaced_and_the_rest_kept():
    page = f'# Title\n\nprose before\n{BEGIN}\nold table\n{END}\nprose after\n'
    assert (
        replace_block(page, 'new table')
        == f'# Title\n\nprose before\n{BEGIN}\nnew table\n{END}\nprose after\n'
    )


@pytest.mark.parametrize('page', ['no markers', f'{END}\n{BEGIN}\n', f'{BEGIN}\n{BEGIN}\n{END}\n'])
def test_a_page_without_one_pair_of_markers_is_refused(page):
    with pytest.raises(ValueError, match='the page needs one line'):
        replace_block(page, 'table')


def test_check_fails_on_a_stale_page_and_passes_once_it_is_written(tmp_path, capsys):
    paper = tmp_path / 'paper.md'
    paper.write_text(f'prose\n{BEGIN}\nhand-written figures\n{END}\n')
    arguments = ['report', '--analyses', str(tmp_path), '--paper', str(paper)]
    assert main([*arguments, '--check']) == 1
    assert 'is not what' in capsys.readouterr().err
    assert 'hand-written figures' in paper.read_text()
    assert main(arguments) == 0
    assert main([*arguments, '--check']) == 0
    assert paper.read_text().startswith(f'prose\n{BEGIN}\nMean +- 95% CI')


def test_the_committed_paper_page_is_what_the_committed_csvs_give(capsys):
    analyses, paper = REPO / 'results' / 'analyses', REPO / 'results' / 'paper.md'
    assert main(['report', '--analyses', str(analyses), '--paper', str(paper), '--check']) == 0, (
        'results/paper.md is stale: run `liom report`'
    )
