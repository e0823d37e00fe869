"""``liom curves``: evaluation-return curves over seeds (mean and 95% CI) as CSV, PNG and SVG.

Reads ``<runs>/<method>/seed*/evaluation.csv`` as written by ``liom train`` (or a method's seeds
from a directory of their own, ``--method NAME=DIR``) and, per method, averages the seeds'
evaluation returns at each evaluation step. The confidence interval is Student's t over the seed
means (5 seeds: t = 2.776), the paper's "average over five runs with a 95% confidence interval".
The figure draws each seed as a thin line under its method's mean and band, so that one diverging
seed shows as itself rather than as a wide band.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from liom_trainer.statistics import confidence_interval

__all__ = [
    'COLUMN_LABELS',
    'METHOD_ORDER',
    'RETURN_COLUMN',
    'MethodCurve',
    'add_parser',
    'format_steps',
    'load_curves',
    'method_directories',
    'present_methods',
    'write_curves',
]


METHOD_ORDER = ('liom', 'fiom', 'nom')
"""The order methods are drawn and tabulated in (the paper's)."""


RETURN_COLUMN = 'eval_return_mean'
"""The column ``liom curves`` draws unless told another."""
COLUMN_LABELS = {
    RETURN_COLUMN: 'evaluation return (100 episodes)',
    'eval_decoder_accuracy': "decoder's action accuracy at step 20 (100 episodes)",
}
"""The vertical axis of a drawn column; another column is labelled by its name."""


def format_steps(steps: float) -> str:
    """A step count as the figures write it: ``10M``, ``2.5M``, ``250k``, ``800``."""
    for size, suffix in ((1_000_000, 'M'), (1_000, 'k')):
        if abs(steps) >= size:
            return f'{steps / size:.3g}{suffix}'
    return f'{steps:.3g}'


def present_methods(runs: Path) -> list[str]:
    """The methods with at least one run under ``runs``: LIOM, FIOM, NOM first, then others by name."""
    found = {path.parent.parent.name for path in runs.glob('*/seed*/evaluation.csv')}
    return [m for m in METHOD_ORDER if m in found] + sorted(found - set(METHOD_ORDER))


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
    seed_runs: tuple[tuple[NDArray[np.int64], NDArray[np.float64]], ...]
    """Each seed's own (steps, returns), uncut: a seed ahead of the others is drawn to its end."""
    column: str = 'eval_return_mean'
    """The ``evaluation.csv`` column :attr:`returns` holds: the evaluation return unless asked otherwise."""

    @property
    def mean(self) -> NDArray[np.float64]:
        """Mean over seeds at each step."""
        mean: NDArray[np.float64] = self.returns.mean(axis=0)
        return mean

    @property
    def ci95(self) -> NDArray[np.float64]:
        """Half-width of the 95% CI of that mean."""
        return confidence_interval(self.returns, axis=0)


def _read(path: Path, column: str) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
    with path.open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    if not rows:
        msg = f'{path}: no evaluations'
        raise ValueError(msg)
    if column not in rows[0]:
        msg = f'{path} has no column {column!r}'
        raise ValueError(msg)
    step = np.array([int(r['step']) for r in rows], np.int64)
    values = np.array([float(r[column]) for r in rows])
    if np.isnan(values).all():
        msg = f'{path}: {column!r} is not logged (NaN in every row)'
        raise ValueError(msg)
    return step, values, float(rows[-1]['wall_time_s'])


def method_directories(runs: Path | None, methods: list[str]) -> dict[str, Path]:
    """Where each method's ``seed*/`` runs are: ``NAME=DIR`` names DIR, a bare name ``runs/NAME``.

    Raises:
        ValueError: A method is named twice, has an empty name, or is bare without ``runs``.
    """
    directories: dict[str, Path] = {}
    for entry in methods:
        name, separator, directory = entry.partition('=')
        if not name or (separator and not directory):
            msg = f'bad method {entry!r}: give NAME or NAME=DIR'
            raise ValueError(msg)
        if name in directories:
            msg = f'method {name!r} is given twice'
            raise ValueError(msg)
        if separator:
            directories[name] = Path(directory)
        elif runs is None:
            msg = f'method {name!r} has no directory: give --runs or {name}=DIR'
            raise ValueError(msg)
        else:
            directories[name] = runs / name
    return directories


def load_curves(methods: dict[str, Path], column: str = RETURN_COLUMN) -> list[MethodCurve]:
    """Read every seed of every method (name -> its ``seed*/`` runs); the mean is over their common length.

    Seeds evaluate every so many *episodes*; where episodes end early (LBF) the seeds' evaluation
    steps differ. Their returns are then interpolated linearly onto one grid: as many evenly
    spaced steps as the shortest seed has evaluations, from 0 to the last step every seed reached
    (all runs that finished their budget end on the same step, so the final point is measured, not
    interpolated). Each seed's whole curve is kept beside it (:attr:`MethodCurve.seed_runs`).
    ``column`` is the ``evaluation.csv`` column drawn (the evaluation return by default).

    Raises:
        ValueError: A method has no runs, or a run does not log ``column``.
    """
    curves = []
    for name, directory in methods.items():
        paths = sorted(directory.glob('seed*/evaluation.csv'))
        if not paths:
            msg = f'no runs of {name!r} (expected {directory}/seed*/evaluation.csv)'
            raise ValueError(msg)
        read = [_read(p, column) for p in paths]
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
                name,
                tuple(p.parent.name for p in paths),
                step,
                returns,
                np.array([w for _, _, w in read]),
                tuple((own_step, own_returns) for own_step, own_returns, _ in read),
                column,
            )
        )
    return curves


def write_curves(curves: list[MethodCurve], csv_path: Path, png_path: Path, title: str) -> None:
    """Write the long-format CSV (step, method, seeds, mean, CI bounds) and the figure.

    The figure is written as ``png_path`` (150 dpi) and beside it as SVG. The curves' column names
    the CSV's mean column (``mean_return`` for the return) and the figure's vertical axis.
    """
    column = curves[0].column if curves else RETURN_COLUMN
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open('w', newline='') as stream:
        writer = csv.writer(stream)
        mean_name = 'mean_return' if column == RETURN_COLUMN else f'mean_{column}'
        writer.writerow(['method', 'step', 'seeds', mean_name, 'ci95_low', 'ci95_high'])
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
    from matplotlib.ticker import FuncFormatter

    figure, axes = pyplot.subplots(figsize=(6.4, 4.0), dpi=150)
    for curve in curves:
        mean, half = curve.mean, curve.ci95
        seeds = len(curve.seeds)
        label = (
            f'{curve.method.upper()}: mean of {seeds} seeds, 95% CI'
            if seeds > 1
            else f'{curve.method.upper()}: one seed'
        )
        if seeds > 1 and max(int(step[-1]) for step, _ in curve.seed_runs) > int(curve.step[-1]):
            label += f' (to {format_steps(int(curve.step[-1]))}, the shortest seed)'
        (line,) = axes.plot(curve.step, mean, linewidth=1.8, label=label)
        colour = line.get_color()
        axes.fill_between(curve.step, mean - half, mean + half, color=colour, alpha=0.2, linewidth=0)
        for step, returns in curve.seed_runs:
            axes.plot(step, returns, color=colour, linewidth=0.6, alpha=0.45)
    if curves:
        # The axis spans the seeds' own returns: a wide interval (few seeds, one diverged) is cut
        # at the edge rather than flattening every curve.
        low = min(float(np.nanmin(r)) for curve in curves for _, r in curve.seed_runs)
        high = max(float(np.nanmax(r)) for curve in curves for _, r in curve.seed_runs)
        margin = 0.05 * (high - low) or 1.0
        axes.set_ylim(low - margin, high + margin)
    axes.xaxis.set_major_formatter(FuncFormatter(lambda value, _: format_steps(value)))
    axes.set_xlabel('environment steps (thin lines: single seeds)')
    axes.set_ylabel(COLUMN_LABELS.get(column, column))
    axes.set_title(title, fontsize='medium')  # the runs' long titles fit the figure's width
    axes.grid(alpha=0.3)
    axes.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(png_path)
    # No date and fixed element ids: the same runs draw the same SVG, so a redrawn figure that
    # did not change leaves no diff in results/.
    with pyplot.rc_context({'svg.hashsalt': 'liom-curves'}):
        figure.savefig(png_path.with_suffix('.svg'), metadata={'Date': None})
    pyplot.close(figure)


def _run(arguments: argparse.Namespace) -> int:
    runs: Path | None = arguments.runs
    if runs is None:
        if arguments.method is None:
            msg = 'give --runs, --method NAME=DIR ..., or both'
            raise ValueError(msg)
        methods = arguments.method
    else:
        methods = arguments.method or present_methods(runs)
    if not methods:
        msg = f'no runs under {runs} (expected <method>/seed*/evaluation.csv)'
        raise ValueError(msg)
    curves = load_curves(method_directories(runs, methods), arguments.column)
    out: Path = arguments.out
    title = arguments.title or (runs or out).name
    write_curves(curves, out.with_suffix('.csv'), out.with_suffix('.png'), title)
    print(f'wrote {out.with_suffix(".csv")}, {out.with_suffix(".png")} and {out.with_suffix(".svg")}')
    value = 'return' if arguments.column == RETURN_COLUMN else arguments.column
    print(f'| method | seeds | final step | final {value} (mean +- 95% CI) | wall time per seed (s) |')
    print('|---|---:|---:|---:|---:|')
    for curve in curves:
        # One seed has no interval; "+- nan" would read as a broken run.
        spread = f'+- {curve.ci95[-1]:.2f}' if len(curve.seeds) > 1 else '(one seed: no CI)'
        print(
            f'| {curve.method} | {len(curve.seeds)} | {int(curve.step[-1]):,} | '
            f'{curve.mean[-1]:.2f} {spread} | {curve.wall_time.mean():.0f} |'
        )
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom curves``."""
    parser = commands.add_parser(
        'curves', help='curves of evaluation return (or another logged column) over seeds (CSV + PNG)'
    )
    parser.add_argument(
        '--runs', type=Path, default=None, help='directory holding <method>/seed*/ run directories'
    )
    parser.add_argument(
        '--method',
        nargs='+',
        default=None,
        help='methods to plot, each NAME (its runs under --runs) or NAME=DIR (DIR/seed*/); '
        'default: every method under --runs',
    )
    parser.add_argument('--out', type=Path, required=True, help='output path without suffix (.csv and .png)')
    parser.add_argument(
        '--title', default='', help='plot title (default: the runs directory name, else the output name)'
    )
    parser.add_argument(
        '--column',
        default=RETURN_COLUMN,
        help=f'the evaluation.csv column drawn (default {RETURN_COLUMN}; Fig. 5: eval_decoder_accuracy)',
    )
    parser.set_defaults(run=_run)
