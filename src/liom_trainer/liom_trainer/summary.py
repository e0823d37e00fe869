"""``liom summary``: one table row per group of runs, from their ``evaluation.csv`` files.

A group is a directory holding one run directory per seed (``<group>/seed<k>/evaluation.csv``).
Each row gives the last evaluation that every seed of the group has reached: the return's mean
and Student-t 95% CI over seeds (each seed's return optionally the mean of its last ``window``
evaluations up to that step: one evaluation is only 100 episodes), the VAE's observation term,
the policy entropy and the share of states played deterministically (for collapse), the
opponent's own return where it differs from the controlled agent's (LBF), and the
preset the runs used, with every field on which they differ from that preset as it is today
(``default + mmd_kernel=gaussian``: a run of an earlier default stays told apart). With
``--per-seed`` a second table gives every run at its own last evaluation: its return, entropy
and deterministic share, and whether it ended degenerate (more than half of its states played
with one action above 99% probability).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from liom_trainer.config import TrainConfig
from liom_trainer.statistics import confidence_interval, estimate_decimals, format_estimate

__all__ = [
    'DEGENERATE_SHARE',
    'GroupSummary',
    'SeedFinal',
    'add_parser',
    'final_evaluations',
    'format_seed_table',
    'format_table',
    'summarise',
    'write_summary',
]

DEGENERATE_SHARE = 0.5
"""A run whose last evaluation played more of its states deterministically than this is degenerate."""


@dataclass(frozen=True)
class GroupSummary:
    """The figures of one group of seeds at their last common step."""

    name: str
    seeds: int
    step: int
    return_mean: float
    return_ci95: float
    observation_term: float
    entropy: float
    deterministic_share: float
    preset: str
    per_seed: tuple[float, ...]
    window: int = 1
    """Evaluations averaged into each seed's return."""
    opponent_return_mean: float = float('nan')
    """The opponent's own return, over seeds as ``return_mean`` (LBF's Table 1 figure)."""
    opponent_return_ci95: float = float('nan')
    environment: str = ''
    """The runs' environment (``/``-joined where they differ), from their configurations."""
    method: str = ''
    """The runs' method, likewise."""
    opponent_ids: str = 'all'
    """The opponent ids the runs trained against, space-separated, or ``all``."""

    @property
    def label(self) -> str:
        """What the group is, for a chart: its method and, if not all, how many opponents it trained with."""
        name = self.method or Path(self.name).name
        if self.opponent_ids != 'all' and '/' not in self.opponent_ids:
            count = len(self.opponent_ids.split())
            name += f', {count} opponent{"s" if count > 1 else ""}'
        return name

    @property
    def opponent_return_differs(self) -> bool:
        """Whether the opponent's return is known and not the controlled agent's (LBF, not MPE)."""
        theirs, ours = self.opponent_return_mean, self.return_mean
        return not (np.isnan(theirs) or np.isclose(theirs, ours, rtol=0, atol=1e-9))


@dataclass(frozen=True)
class SeedFinal:
    """One run at its own last evaluation."""

    run: str
    step: int
    return_mean: float
    return_ci95: float
    """Over the evaluation's episodes."""
    entropy: float
    deterministic_share: float

    @property
    def degenerate(self) -> bool:
        """Whether the policy collapsed to (mostly) one action per state."""
        return self.deterministic_share > DEGENERATE_SHARE


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / 'evaluation.csv').open(newline='') as stream:
        return list(csv.DictReader(stream))


def _finished(run: Path, rows: list[dict[str, str]]) -> bool:
    """Whether ``run`` reached the budget of its own configuration."""
    path = run / 'config.json'
    if not path.exists():
        return False
    budget = json.loads(path.read_text()).get('total_steps')
    return isinstance(budget, int) and int(rows[-1]['step']) >= budget


def summarise(group: Path, window: int = 1, finished: bool = False) -> GroupSummary:
    """Summarise the seeds under ``group``, each seed's return averaged over its last ``window`` evaluations.

    With ``finished`` only the seeds that reached their configured budget count, so that a seed
    still training does not pull the group back to its step.

    Raises:
        ValueError: ``group`` holds no run with an evaluation after the initial one (with
            ``finished``: no finished run), or ``window`` is below 1.
    """
    if window < 1:
        msg = f'the evaluation window must be at least 1, got {window}'
        raise ValueError(msg)
    runs = sorted(path.parent for path in group.glob('seed*/evaluation.csv'))
    if finished:
        runs = [run for run in runs if _finished(run, _rows(run))]
    tables = [rows for rows in (_rows(run) for run in runs) if len(rows) > 1]
    if not tables:
        what = 'that reached its budget' if finished else 'with an evaluation after step 0'
        msg = f'{group}: no seed*/evaluation.csv {what}'
        raise ValueError(msg)
    step = min(int(rows[-1]['step']) for rows in tables)
    # The last row of each seed at or before the common step (LBF seeds evaluate at different steps).
    reached = [[row for row in rows if int(row['step']) <= step] for rows in tables]
    last = [rows[-1] for rows in reached]

    def column(name: str) -> np.ndarray:
        return np.array([float(row.get(name) or 'nan') for row in last])

    def window_means(name: str) -> np.ndarray:
        return np.array([np.mean([float(r.get(name) or 'nan') for r in rows[-window:]]) for rows in reached])

    returns = window_means('eval_return_mean')
    opponent = window_means('eval_opponent_return_mean')
    paths = [run / 'config.json' for run in runs]
    configs = [json.loads(path.read_text()) for path in paths if path.exists()]
    presets = sorted({_preset_label(config) for config in configs})

    def stored(name: str) -> str:
        return '/'.join(sorted({str(config.get(name, '')) for config in configs}))

    opponents = {' '.join(str(i) for i in config.get('opponent_ids') or []) or 'all' for config in configs}
    return GroupSummary(
        name=str(group),
        seeds=len(tables),
        step=step,
        return_mean=float(returns.mean()),
        return_ci95=_ci95(returns),
        observation_term=float(column('observation_reconstruction').mean()),
        entropy=float(column('eval_entropy').mean()),
        deterministic_share=float(column('eval_deterministic_share').mean()),
        preset='/'.join(presets) or 'none',
        per_seed=tuple(float(r) for r in returns),
        window=window,
        opponent_return_mean=float(opponent.mean()),
        opponent_return_ci95=_ci95(opponent),
        environment=stored('env'),
        method=stored('method'),
        opponent_ids='/'.join(sorted(opponents)) or 'all',
    )


def _ci95(per_seed: np.ndarray) -> float:
    """Half-width of the 95% CI of the mean over seeds; NaN for one seed."""
    return float(confidence_interval(per_seed)) if len(per_seed) > 1 else float('nan')


def _preset_label(stored: dict[str, object]) -> str:
    """The run's preset and the fields on which it differs from that preset today."""
    try:
        config = TrainConfig.from_json(stored)
    except (TypeError, ValueError):
        return f'{stored.get("preset", "none")} (configuration unreadable here)'
    changes = ', '.join(f'{name}={value}' for name, value in config.preset_overrides().items())
    return f'{config.preset} + {changes}' if changes else config.preset


def final_evaluations(group: Path) -> list[SeedFinal]:
    """Every run under ``group`` (``seed*/``) at its last evaluation, in seed order."""
    finals = []
    for path in sorted(group.glob('seed*/evaluation.csv')):
        last = _rows(path.parent)[-1]
        finals.append(
            SeedFinal(
                run=str(path.parent),
                step=int(last['step']),
                return_mean=float(last['eval_return_mean']),
                return_ci95=float(last.get('eval_return_ci95') or 'nan'),
                entropy=float(last.get('eval_entropy') or 'nan'),
                deterministic_share=float(last.get('eval_deterministic_share') or 'nan'),
            )
        )
    return finals


def format_seed_table(finals: list[SeedFinal]) -> str:
    """A Markdown table of ``finals``, one row per run."""
    lines = [
        '| run | step | return (mean +- 95% CI over episodes) | entropy | deterministic share | degenerate |',
        '|---|---:|---:|---:|---:|---|',
    ]
    for f in finals:
        lines.append(
            f'| {f.run} | {f.step:,} | {format_estimate(f.return_mean, f.return_ci95)} | {f.entropy:.3f} '
            f'| {f.deterministic_share:.3f} | {"yes" if f.degenerate else "no"} |'
        )
    return '\n'.join(lines)


def format_table(summaries: list[GroupSummary]) -> str:
    """A Markdown table of ``summaries``.

    The opponent's return gets a column of its own only where some group's differs from the
    controlled agent's: with a shared reward (the particle tasks) it would repeat the return.
    """
    windows = sorted({s.window for s in summaries})
    over = ''
    if windows != [1]:
        over = f', each seed the mean of its last {"/".join(str(w) for w in windows)} evaluations'
    opponent = any(s.opponent_return_differs for s in summaries)
    lines = [
        f'| runs | preset | seeds | step | return (mean +- 95% CI{over}) | per seed '
        + ("| opponent's return " if opponent else '')
        + '| observation term | entropy | deterministic share |',
        '|---|---|---:|---:|---:|---|' + ('---:|' if opponent else '') + '---:|---:|---:|',
    ]
    for s in summaries:
        decimals = estimate_decimals(s.return_mean, s.return_ci95)
        seeds = ', '.join(f'{r:.{decimals}f}' for r in s.per_seed)
        theirs = f'| {format_estimate(s.opponent_return_mean, s.opponent_return_ci95)} ' if opponent else ''
        estimate = format_estimate(s.return_mean, s.return_ci95)
        lines.append(
            f'| {s.name} | {s.preset} | {s.seeds} | {s.step:,} | {estimate} '
            f'| {seeds} {theirs}| {s.observation_term:.3f} | {s.entropy:.3f} | {s.deterministic_share:.3f} |'
        )
    return '\n'.join(lines)


def write_summary(summaries: list[GroupSummary], stem: Path, title: str) -> tuple[Path, Path]:
    """The groups' returns as ``stem.csv`` (one row per group) and ``stem.png`` (mean, 95% CI, seeds).

    Each CSV row also names the group's environment, method and opponent ids, read from its runs'
    configurations, so that a reader of the CSV (``liom report``) need not parse group names.

    The paper's ablation and opponent-count figures (Fig. 6, 7) are such a chart of groups.
    """
    stem.parent.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = stem.with_suffix('.csv'), stem.with_suffix('.png')
    with csv_path.open('w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(
            [
                'group',
                'environment',
                'method',
                'opponent_ids',
                'preset',
                'seeds',
                'step',
                'window',
                'return_mean',
                'return_ci95',
                'per_seed',
            ]
        )
        for s in summaries:
            per_seed = ' '.join(f'{r:.6g}' for r in s.per_seed)
            writer.writerow(
                [
                    s.name,
                    s.environment,
                    s.method,
                    s.opponent_ids,
                    s.preset,
                    s.seeds,
                    s.step,
                    s.window,
                    f'{s.return_mean:.6g}',
                    f'{s.return_ci95:.6g}',
                    per_seed,
                ]
            )
    from liom_trainer.analysis_figures import draw_groups  # matplotlib only when a chart is asked for

    draw_groups(
        png_path,
        [(s.label, s.return_mean, s.return_ci95, s.per_seed) for s in summaries],
        sorted({s.window for s in summaries}),
        title,
    )
    return csv_path, png_path


def _run(arguments: argparse.Namespace) -> int:
    groups = arguments.groups
    if arguments.finished:
        # A grid still training has groups with no seed at its budget yet: they are left out.
        groups = [
            group
            for group in groups
            if any(_finished(run.parent, _rows(run.parent)) for run in group.glob('seed*/evaluation.csv'))
        ]
        for group in sorted(set(arguments.groups) - set(groups)):
            print(f'liom summary: {group} has no seed at its budget yet; left out', file=sys.stderr)
        if not groups:
            msg = 'no group has a seed that reached its budget'
            raise ValueError(msg)
    summaries = [summarise(group, arguments.window, arguments.finished) for group in groups]
    print(format_table(summaries))
    if arguments.out is not None:
        for path in write_summary(summaries, arguments.out, arguments.title or arguments.out.name):
            print(f'wrote {path}')
    if arguments.per_seed:
        print()
        print(format_seed_table([f for group in arguments.groups for f in final_evaluations(group)]))
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom summary``."""
    parser = commands.add_parser('summary', help='a table of groups of seeds: return, VAE term, collapse')
    parser.add_argument('groups', type=Path, nargs='+', help='directories holding seed<k>/ run directories')
    parser.add_argument(
        '--window',
        type=int,
        default=1,
        help="evaluations averaged into each seed's return, up to the common step (default 1: the last)",
    )
    parser.add_argument(
        '--finished',
        action='store_true',
        help='count only the seeds that reached their budget (total_steps of their config.json); '
        'a group with none is left out',
    )
    parser.add_argument(
        '--per-seed', action='store_true', help='also every run at its own last evaluation, collapse flagged'
    )
    parser.add_argument(
        '--out',
        type=Path,
        default=None,
        help="also write the groups' returns to OUT.csv and a chart to OUT.png (such as Fig. 6 and 7)",
    )
    parser.add_argument('--title', default='', help='title of the chart (default: the name of OUT)')
    parser.set_defaults(run=_run)
