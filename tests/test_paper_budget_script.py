"""results/paper_budget.sh: the grid is published, and a checkout of a finished grid trains nothing."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEEDS = range(5)


def _checkout(root: Path) -> Path:
    """A project tree with the scripts and the installed environment."""
    (root / 'results').mkdir(parents=True)
    for script in ('paper_budget.sh', 'grid_runs.sh'):
        shutil.copy(ROOT / 'results' / script, root / 'results')
    (root / '.venv').symlink_to(ROOT / '.venv')
    return root


def _paper_budget(root: Path) -> str:
    environment = {
        **os.environ,
        'STEPS': '1000',
        'METHODS': 'nom',
        'JOBS': '2',
        'OPTIONS': '--eval-every-episodes 10 --eval-episodes 2',
    }
    done = subprocess.run(
        ['bash', 'results/paper_budget.sh', 'speaker_listener'],
        cwd=root,
        env=environment,
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout


def test_the_grid_is_published_and_a_checkout_of_it_finished_trains_nothing(tmp_path):
    first = _checkout(tmp_path / 'first')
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

    fresh = _checkout(tmp_path / 'fresh')
    shutil.copytree(first / 'results' / 'paper_budget', fresh / 'results' / 'paper_budget')
    out = _paper_budget(fresh)
    for seed in SEEDS:
        assert f'speaker_listener nom seed {seed}: finished (published)' in out
        assert not (fresh / 'runs' / 'paper_budget' / 'speaker_listener' / 'nom' / f'seed{seed}').exists()
        kept = fresh / 'results' / 'paper_budget' / 'speaker_listener' / 'nom' / f'seed{seed}'
        original = published / 'nom' / f'seed{seed}'
        assert (kept / 'evaluation.csv').read_bytes() == (original / 'evaluation.csv').read_bytes()
