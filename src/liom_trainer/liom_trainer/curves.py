"""``liom curves``: evaluation-return curves over seeds (mean and 95% CI) as CSV and PNG.

Reads ``<runs>/<method>/seed*/evaluation.csv`` as written by ``liom train`` and, per method,
averages the seeds' evaluation returns at each evaluation step. The confidence interval is
Student's t over the seed means (5 seeds: t = 2.776), the paper's "average over five runs with a
95% confidence interval".
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from liom_trainer.statistics import confidence_interval

__all__ = ['MethodCurve', 'add_parser', 'load_curves', 'write_curves']


@dataclass(frozen=True)
class MethodCurve:
    """One method's evaluation returns over seeds."""

    method: str
    seeds: tuple[str, ...]
    step: NDArray[np.int64]
    """Evaluation steps shared by every seed."""
    returns: NDArray[np.float64]
    """Evaluation return, (seeds, steps)."""
    wall_time: NDArray[np.float64]
    """Training wall time of each seed at its last evaluation, seconds."""

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean over seeds at each step."""
        mean: NDArray[np.float64] = self.returns.mean(axis=0)
        return mean

    @property
    def ci95(self) -> NDArray[np.float64]:
        """Half-width of the 95% CI of that mean."""
        return confidence_interval(self.returns, axis=0)


def _read(path: Path) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
    with path.open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    if not rows:
        msg = f'{path}: no evaluations'
        raise ValueError(msg)
    step = np.array([int(r['step']) for r in rows], np.int64)
    returns = np.array([float(r['eval_return_mean']) for r in rows])
    return step, returns, float(rows[-1]['wall_time_s'])


def load_curves(runs: Path, methods: list[str]) -> list[MethodCurve]:
    """Read every seed of every method under ``runs``; seeds are cut to their common length.

    Seeds evaluate every so many *episodes*; where episodes end early (LBF) the seeds' evaluation
    steps differ. Their returns are then interpolated linearly onto one grid: as many evenly
    spaced steps as the shortest seed has evaluations, from 0 to the last step every seed reached
    (all runs that finished their budget end on the same step, so the final point is measured, not
    interpolated).

    Raises:
        ValueError: A method has no runs.
    """
    curves = []
    for name in methods:
        paths = sorted((runs / name).glob('seed*/evaluation.csv'))
        if not paths:
            msg = f'no runs of {name!r} under {runs} (expected {runs / name}/seed*/evaluation.csv)'
            raise ValueError(msg)
        read = [_read(p) for p in paths]
        length = min(len(step) for step, _, _ in read)
        step = read[0][0][:length]
        if all(np.array_equal(other[:length], step) for other, _, _ in read):
            returns = np.stack([r[:length] for _, r, _ in read])
        else:
            last = min(int(other[-1]) for other, _, _ in read)
            step = np.linspace(0, last, length).round().astype(np.int64)
            returns = np.stack([np.interp(step, other, r) for other, r, _ in read])
        curves.append(
            MethodCurve(
                name, tuple(p.parent.name for p in paths), step, returns, np.array([w for _, _, w in read])
            )
        )
    return curves


def write_curves(curves: list[MethodCurve], csv_path: Path, png_path: Path, title: str) -> None:
    """Write the long-format CSV (step, method, seeds, mean, CI bounds) and the PNG plot."""
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open('w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(['method', 'step', 'seeds', 'mean_return', 'ci95_low', 'ci95_high'])
        for curve in curves:
            for step, mean, half in zip(curve.step, curve.mean, curve.ci95, strict=True):
                writer.writerow(
                    [
                        curve.method,
                        int(step),
                        len(curve.seeds),
                        f'{mean:.4f}',
                        f'{mean - half:.4f}',
                        f'{mean + half:.4f}',
                    ]
                )
    import matplotlib

    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, axes = pyplot.subplots(figsize=(6.4, 4.0), dpi=120)
    for curve in curves:
        mean, half = curve.mean, curve.ci95
        axes.plot(curve.step, mean, label=f'{curve.method.upper()} ({len(curve.seeds)} seeds)')
        axes.fill_between(curve.step, mean - half, mean + half, alpha=0.25)
    axes.set_xlabel('environment steps')
    axes.set_ylabel('evaluation return (100 episodes)')
    axes.set_title(title)
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(png_path)
    pyplot.close(figure)


def _run(arguments: argparse.Namespace) -> int:
    curves = load_curves(arguments.runs, arguments.method)
    out: Path = arguments.out
    write_curves(
        curves, out.with_suffix('.csv'), out.with_suffix('.png'), arguments.title or arguments.runs.name
    )
    print(f'wrote {out.with_suffix(".csv")} and {out.with_suffix(".png")}')
    print('| method | seeds | final step | final return (mean +- 95% CI) | wall time per seed (s) |')
    print('|---|---:|---:|---:|---:|')
    for curve in curves:
        print(
            f'| {curve.method} | {len(curve.seeds)} | {int(curve.step[-1]):,} | '
            f'{curve.mean[-1]:.2f} +- {curve.ci95[-1]:.2f} | {curve.wall_time.mean():.0f} |'
        )
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom curves``."""
    parser = commands.add_parser('curves', help='curves of evaluation return over seeds (CSV + PNG)')
    parser.add_argument(
        '--runs', type=Path, required=True, help='directory holding <method>/seed*/ run directories'
    )
    parser.add_argument('--method', nargs='+', default=['liom', 'fiom', 'nom'], help='methods to plot')
    parser.add_argument('--out', type=Path, required=True, help='output path without suffix (.csv and .png)')
    parser.add_argument('--title', default='', help='plot title (default: the runs directory name)')
    parser.set_defaults(run=_run)
