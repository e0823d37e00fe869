"""results/ablations.sh: a grid is published, and a fresh checkout resumes it from what was committed."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

from tests.grid_scripts import checkout, run_script

GRID = 'results/ablations/tiny.grid'


def _checkout(root: Path) -> Path:
    """A project tree with the script, a one-line grid and the installed environment."""
    checkout(root, 'ablations.sh')
    (root / 'results' / 'ablations').mkdir()
    (root / GRID).write_text(
        '# NOM, evaluated often\ntiny_nom speaker_listener nom --eval-every-episodes 10 --eval-episodes 2\n'
    )
    return root


def _ablations(root: Path, steps: int, *flags: str, window: int | None = None, keep: bool = False) -> str:
    environment = {'STEPS': str(steps), 'SEEDS': '0', 'JOBS': '1', 'KEEP_CHECKPOINTS': '1' if keep else '0'}
    if window is not None:
        environment['WINDOW'] = str(window)
    return run_script(root, 'ablations.sh', *flags, GRID, **environment)


def _steps(path: Path) -> list[int]:
    with path.open(newline='') as stream:
        return [int(row['step']) for row in csv.DictReader(stream)]


def test_a_grid_is_published_and_a_fresh_checkout_resumes_an_unfinished_run(tmp_path):
    first = _checkout(tmp_path / 'first')
    out = _ablations(first, 1000, keep=True)
    published = first / 'results' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0'
    assert _steps(published / 'evaluation.csv')[-1] == 1000
    assert not (published / 'checkpoint.npz').exists()  # finished: its checkpoint stays out
    # ... except where asked to keep it, for the analyses, apart from the grid's results.
    trained = first / 'runs' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0' / 'checkpoint.npz'
    kept = first / 'results' / 'ablations' / 'tiny_checkpoints' / 'tiny_nom' / 'seed0'
    assert sorted(p.name for p in kept.iterdir()) == ['checkpoint.npz']
    assert (kept / 'checkpoint.npz').read_bytes() == trained.read_bytes()
    assert 'results/ablations/tiny/tiny_nom' in (first / 'results' / 'ablations' / 'tiny.md').read_text()
    assert 'tiny_nom' in out

    # The same run as if stopped at 1,000 of 2,000 steps: a snapshot publishes its checkpoint.
    run = first / 'runs' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0'
    config = json.loads((run / 'config.json').read_text())
    (run / 'config.json').write_text(json.dumps({**config, 'total_steps': 2000}))
    _ablations(first, 2000, '--snapshot', window=2)
    assert (published / 'checkpoint.npz').exists()
    tables = (first / 'results' / 'ablations' / 'tiny.md').read_text()
    assert tables.count('results/ablations/tiny/tiny_nom') == 2  # the last evaluation, then the last two

    # A checkout of what was committed (results only, no runs) continues it to 2,000 steps.
    fresh = _checkout(tmp_path / 'fresh')
    shutil.rmtree(fresh / 'results' / 'ablations')
    shutil.copytree(first / 'results' / 'ablations', fresh / 'results' / 'ablations')
    _ablations(fresh, 2000)
    resumed = fresh / 'results' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0'
    steps = _steps(resumed / 'evaluation.csv')
    assert steps[-1] == 2000
    assert steps[: len(_steps(published / 'evaluation.csv'))] == _steps(published / 'evaluation.csv')
    log = (fresh / 'runs' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0.log').read_text()
    assert 'resum' in log.lower(), log
    assert not (resumed / 'checkpoint.npz').exists()

    # A checkout of the finished run does not train it again.
    again = _checkout(tmp_path / 'again')
    shutil.rmtree(again / 'results' / 'ablations')
    shutil.copytree(fresh / 'results' / 'ablations', again / 'results' / 'ablations')
    out = _ablations(again, 2000)
    assert 'tiny_nom seed 0: published without a checkpoint (finished), not trained again' in out
    assert not (again / 'runs' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0').exists()
    kept = again / 'results' / 'ablations' / 'tiny' / 'tiny_nom' / 'seed0' / 'evaluation.csv'
    assert kept.read_bytes() == (resumed / 'evaluation.csv').read_bytes()
    assert 'results/ablations/tiny/tiny_nom' in (again / 'results' / 'ablations' / 'tiny.md').read_text()
