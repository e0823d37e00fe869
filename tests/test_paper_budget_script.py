"""results/paper_budget.sh: the grid is published, and a checkout of a finished grid trains nothing."""

from __future__ import annotations

import shutil
from pathlib import Path

from tests.grid_scripts import checkout, run_script

SEEDS = range(5)


def _paper_budget(root: Path) -> str:
    return run_script(
        root,
        'paper_budget.sh',
        'speaker_listener',
        STEPS='1000',
        METHODS='nom',
        JOBS='2',
        OPTIONS='--eval-every-episodes 10 --eval-episodes 2',
    )


def test_the_grid_is_published_and_a_checkout_of_it_finished_trains_nothing(tmp_path):
    first = checkout(tmp_path / 'first', 'paper_budget.sh')
    _paper_budget(first)
    published = first / 'results' / 'paper_budget' / 'speaker_listener'
    for seed in SEEDS:
        run = published / 'nom' / f'seed{seed}'
        assert (run / 'evaluation.csv').read_text().splitlines()[-1].startswith('1000,')
        assert (run / 'config.json').exists()
        assert not (run / 'checkpoint.npz').exists()  # finished: its checkpoint stays out
    table = (published.parent / 'speaker_listener.md').read_text()
    assert 'results/paper_budget/speaker_listener/nom' in table
    for drawn in ('speaker_listener.csv', 'speaker_listener.png'):
        assert (published.parent / drawn).stat().st_size > 0

    fresh = checkout(tmp_path / 'fresh', 'paper_budget.sh')
    shutil.copytree(first / 'results' / 'paper_budget', fresh / 'results' / 'paper_budget')
    out = _paper_budget(fresh)
    for seed in SEEDS:
        assert f'speaker_listener nom seed {seed}: finished (published)' in out
        assert not (fresh / 'runs' / 'paper_budget' / 'speaker_listener' / 'nom' / f'seed{seed}').exists()
        kept = fresh / 'results' / 'paper_budget' / 'speaker_listener' / 'nom' / f'seed{seed}'
        original = published / 'nom' / f'seed{seed}'
        assert (kept / 'evaluation.csv').read_bytes() == (original / 'evaluation.csv').read_bytes()
