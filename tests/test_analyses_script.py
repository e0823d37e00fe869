"""results/analyses.sh: the grids' figures are drawn from what they have finished, and paper.md follows."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

from tests.grid_scripts import checkout, run_script

from liom_trainer.config import TrainConfig
from liom_trainer.paper_report import BEGIN, END, estimate
from liom_trainer.training import CSV_COLUMNS


def _run(
    run: Path, method: str, returns: list[float], budget: int, env: str = 'speaker_listener_mpe'
) -> None:
    """A run of ``method`` with one evaluation per 1,000 steps, ``budget`` its configured total.

    Its decoder's accuracy at each evaluation is the return's share of the last one.
    """
    run.mkdir(parents=True)
    config = TrainConfig.from_preset('default', env=env, method=method, total_steps=budget)
    (run / 'config.json').write_text(json.dumps(config.to_json()))
    with (run / 'evaluation.csv').open('w', newline='') as stream:
        writer = csv.DictWriter(stream, CSV_COLUMNS, restval='nan')
        writer.writeheader()
        for k, value in enumerate(returns):
            accuracy = returns[-1] / value
            writer.writerow(
                {
                    'step': 1000 * k,
                    'eval_return_mean': value,
                    'eval_opponent_return_mean': value,
                    'eval_decoder_accuracy': accuracy,
                }
            )


def _checkout(root: Path) -> Path:
    checkout(root, 'analyses.sh')
    (root / 'results' / 'paper.md').write_text(f'# The paper beside us\n\n{BEGIN}\n{END}\n\nprose kept\n')
    git = ['git', '-C', str(root), '-c', 'user.name=t', '-c', 'user.email=t@t']
    subprocess.run([*git, 'init', '-q'], check=True)
    subprocess.run([*git, 'commit', '-q', '--allow-empty', '-m', 'tree'], check=True)
    return root


def test_fig_6_is_drawn_from_the_finished_seeds_and_the_paper_page_is_rewritten(tmp_path):
    root = _checkout(tmp_path / 'project')
    ablations = root / 'results' / 'ablations'
    full = [[-40.0, -8.0, -7.0], [-40.0, -7.5, -6.5]]
    for seed, returns in enumerate(full):
        _run(ablations / 'input_scale_10m' / 'liom_sl_mpe' / f'seed{seed}', 'liom', returns, 2000)
    obs_act = ablations / 'sl_encoder_inputs' / 'liom_obs_act' / 'seed0'
    _run(obs_act, 'liom_obs_act', [-40.0, -15.0, -15.5], 2000)
    _run(ablations / 'sl_encoder_inputs' / 'liom_obs_rew' / 'seed0', 'liom_obs_rew', [-40.0, -7.0], 2000)

    out = run_script(root, 'analyses.sh', 'encoder-inputs', 'opponent-count', 'report')

    assert 'dsl_encoder_inputs has no runs yet; skipped' in out
    assert 'dsl_opponent_count has no runs yet; skipped' in out
    figure = root / 'results' / 'analyses' / 'sl_encoder_inputs'
    with figure.with_suffix('.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    # liom_obs_rew has not reached its budget: left out; each seed the mean of its last 40 (all 3).
    assert [r['method'] for r in rows] == ['liom', 'liom_obs_act']
    assert [r['per_seed'] for r in rows] == ['-18.3333 -18', '-23.5']
    assert figure.with_suffix('.png').stat().st_size > 0
    assert 'has no seed at its budget yet; left out' in figure.with_suffix('.log').read_text()
    page = (root / 'results' / 'paper.md').read_text()
    assert '| Fig 6 | speaker-listener | ' in page
    assert f'full {estimate([-55 / 3, -18.0])}; (obs, act) {estimate([-23.5])}' in page
    assert page.endswith(f'{END}\n\nprose kept\n')


def test_fig_5s_curve_draws_each_method_that_has_started_and_skips_a_grid_without_runs(tmp_path):
    root = _checkout(tmp_path / 'project')
    curve = root / 'results' / 'ablations' / 'dsl_decoder_curve'
    _run(curve / 'liom_dsl' / 'seed0', 'liom', [-40.0, -20.0, -16.0], 10_000, 'double_speaker_listener_mpe')

    out = run_script(root, 'analyses.sh', 'decoder-curve', 'report')

    # FIOM has not started: the figure has LIOM alone, as far as it has come.
    assert 'sl_decoder_curve has no runs yet; skipped' in out
    figure = root / 'results' / 'analyses' / 'dsl_decoder_curve'
    with figure.with_suffix('.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert {r['method'] for r in rows} == {'liom'}
    assert [float(r['mean_eval_decoder_accuracy']) for r in rows] == [0.4, 0.8, 1.0]
    assert figure.with_suffix('.png').stat().st_size > 0
    page = (root / 'results' / 'paper.md').read_text()
    row = next(line for line in page.splitlines() if line.startswith('| Fig 5, over training | double'))
    assert 'LIOM 1.000 at 2k, 1.000 at 2k (one seed: a lead)' in row
    assert 'FIOM' not in row
