"""``liom report``: the analyses' table of ``results/paper.md``, regenerated from the committed CSVs.

Every figure of the table is computed here from the files ``bash results/analyses.sh`` writes
under ``results/analyses/`` (``liom analyse``, ``liom summary --out``, ``liom curves``), and
set beside what the paper reports. The table replaces what stands between :data:`BEGIN` and
:data:`END` in the page; the page's prose around it stays as written. A figure from fewer than
5 seeds is labelled a lead, and an analysis whose CSV is not there yet says which grid makes it.
``--check`` writes nothing and fails if the page is not what the CSVs give.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from liom_trainer.curves import format_steps
from liom_trainer.statistics import confidence_interval, format_estimate

__all__ = [
    'BEGIN',
    'END',
    'FULL_SEEDS',
    'TASKS',
    'Task',
    'add_parser',
    'estimate',
    'render_report',
    'replace_block',
]

BEGIN = '<!-- liom report: begin (written by `liom report` from results/analyses/; edit that, not this) -->'
"""The line after which the generated table starts."""
END = '<!-- liom report: end -->'
"""The line before which it ends."""
FULL_SEEDS = 5
"""Seeds for a result to count; fewer make a lead."""


@dataclass(frozen=True)
class Task:
    """One of the paper's tasks: where its CSVs are and what the paper says of it."""

    env: str
    """Environment name, the prefix of the ``liom analyse`` files."""
    label: str
    grid: str
    """Prefix of its grids' files (``<grid>_encoder_inputs.csv``, ``<grid>_decoder_curve.csv``)."""
    fig3: str
    table1: tuple[str, str]
    """The paper's Table 1: the opponent's return with the decoder, with its own policy."""
    fig6: str


TASKS = (
    Task(
        'speaker_listener_mpe',
        'speaker-listener',
        'sl',
        'three clusters by the colour only the speaker sees',
        ('-6.6 +- 0.6', '-6.3 +- 0.2'),
        'the reward and the observation matter most; (obs, act) overlaps (act, rew)',
    ),
    Task(
        'double_speaker_listener_mpe',
        'double speaker-listener',
        'dsl',
        'three clusters by the colour only the speaker sees',
        ('-14.6 +- 1.4', '-14.4 +- 1'),
        'worse without the actions or without the observations; the reward of little use',
    ),
    Task(
        'level_based_foraging_full_sight',
        'foraging',
        'lbf',
        'a panel, not discussed in the text (no private colour)',
        ('0.27 +- 0.04', '0.34 +- 0.02'),
        'worse only without the observation',
    ),
)
"""The paper's three tasks, in its order."""

_INPUTS = {
    'liom': 'full',
    'liom_obs_act': '(obs, act)',
    'liom_obs_rew': '(obs, rew)',
    'liom_act_rew': '(act, rew)',
}
"""Fig. 6's variants by method name, in the paper's order."""
_METHODS = ('liom', 'fiom', 'nom')
Rows = list[dict[str, str]]
"""A CSV file's rows by column name."""


def _lead(seeds: int) -> str:
    if seeds >= FULL_SEEDS:
        return f'{seeds} seeds'
    return 'one seed: a lead' if seeds == 1 else f'{seeds} seeds: a lead'


def estimate(values: Sequence[float] | NDArray[np.float64]) -> str:
    """Mean +- 95% CI over seeds with the seed count; a single value is shown alone, as a lead."""
    array = np.asarray(values, np.float64)
    if len(array) == 0:
        return 'none'
    if len(array) == 1:
        return f'{array[0]:.4g} ({_lead(1)})'
    return f'{format_estimate(float(array.mean()), float(confidence_interval(array)))} ({_lead(len(array))})'


def _read(path: Path) -> Rows:
    with path.open(newline='') as stream:
        return list(csv.DictReader(stream))


def _values(rows: Rows, column: str, **match: str) -> list[float]:
    return [float(r[column]) for r in rows if all(r[k] == v for k, v in match.items())]


def _embeddings(rows: Rows) -> str:
    parts = []
    for label, name in (('private', 'the private colour'), ('opponent_id', "the opponent's id")):
        accuracy = _values(rows, 'held_out_accuracy', label=label)
        if accuracy:
            chance = float(np.mean(_values(rows, 'chance', label=label)))
            parts.append(f'{name} {estimate(accuracy)}, chance {chance:.2f}')
    return 'linear probe of mu(z_20), held-out accuracy: ' + '; '.join(parts)


def _convergence(table: Rows) -> str:
    rows = {int(r['step']): r for r in table}
    # The last step is the reference itself (distance 0), so the curve is read up to the one before.
    end = max(rows) - 1
    first, last = rows[min(rows)], rows[end]
    shown = ', '.join(
        f't={t}: {float(rows[t]["mean"]):.2f} +- {float(rows[t]["mean"]) - float(rows[t]["ci95_low"]):.2f}'
        for t in (1, 10, 20, end)
        if t in rows
    )
    fall = 1 - float(last['mean']) / float(first['mean'])
    seeds = _lead(int(first['seeds']))
    return f'distance of mu(z_t) to mu(z_{max(rows)}): {shown} ({fall:.0%} below t=1; {seeds})'


def _decoder_accuracy(rows: Rows) -> str:
    return ', '.join(
        f'{name.upper()} {estimate(_values(rows, "action_accuracy", method=name))}'
        for name in _METHODS
        if _values(rows, 'action_accuracy', method=name)
    )


def _decoder_as_opponent(rows: Rows) -> str:
    decoder = np.array(_values(rows, 'opponent_return_decoder', method='liom'))
    policy = np.array(_values(rows, 'opponent_return_policy', method='liom'))
    episodes = int(next(r['episodes'] for r in rows if r['method'] == 'liom'))
    difference = decoder - policy
    half = float(confidence_interval(difference)) if len(difference) > 1 else math.nan
    altered = (
        'undecided (one seed)'
        if math.isnan(half)
        else ('not significantly altered' if abs(difference.mean()) <= half else 'altered')
    )
    return (
        f'decoder {estimate(decoder)}, policy {estimate(policy)} ({episodes:,} episodes a seed); '
        f'decoder - policy on the same episodes {format_estimate(float(difference.mean()), half)}: {altered}'
    )


def _decoder_curve(rows: Rows) -> str:
    column = next(c for c in rows[0] if c.startswith('mean_'))
    parts = []
    for name in _METHODS:
        own = [r for r in rows if r['method'] == name]
        if not own:
            continue
        steps = np.array([int(r['step']) for r in own])
        shown = []
        for wanted in (1_000_000, int(steps[-1])):
            row = own[int(np.abs(steps - wanted).argmin())]
            mean = float(row[column])
            half = mean - float(row['ci95_low'])
            # One seed has no interval: its value alone, as estimate() shows it.
            value = f'{mean:.3f}' if math.isnan(half) else f'{mean:.3f} +- {half:.3f}'
            shown.append(f'{value} at {format_steps(int(row["step"]))}')
        parts.append(f'{name.upper()} {", ".join(shown)} ({_lead(int(own[0]["seeds"]))})')
    return '; '.join(parts)


def _separation(group: dict[str, str], reference: dict[str, str]) -> str:
    """Where a summary row's return lies against another's, beyond both 95% intervals."""
    mean, ci = float(group['return_mean']), float(group['return_ci95'])
    reference_mean, reference_ci = float(reference['return_mean']), float(reference['return_ci95'])
    if math.isnan(ci) or math.isnan(reference_ci):
        return 'undecided (one seed)'
    if mean + ci < reference_mean - reference_ci:
        return 'below'
    return 'above' if mean - ci > reference_mean + reference_ci else 'level'


def _group_estimate(row: dict[str, str]) -> str:
    per_seed = [float(v) for v in row['per_seed'].split()]
    return estimate(per_seed)


def _encoder_inputs(table: Rows) -> str:
    rows = {r['method']: r for r in table}
    parts = [f'{label} {_group_estimate(rows[name])}' for name, label in _INPUTS.items() if name in rows]
    verdict = ''
    if 'liom' in rows:
        found = {
            label: _separation(rows[name], rows['liom'])
            for name, label in _INPUTS.items()
            if name in rows and name != 'liom'
        }
        verdict = '; against full LIOM: ' + ', '.join(f'{label} {side}' for label, side in found.items())
        if not found:
            verdict = '; no ablated variant has a seed at its budget yet'
    return '; '.join(parts) + verdict


def _opponent_count(rows: Rows) -> str:
    by_count: dict[str, dict[str, dict[str, str]]] = {}
    for row in rows:
        count = 'all' if row['opponent_ids'] == 'all' else str(len(row['opponent_ids'].split()))
        by_count.setdefault(count, {})[row['method']] = row
    order = sorted(by_count, key=lambda k: math.inf if k == 'all' else int(k))
    lines = []
    for count in order:
        methods = by_count[count]
        shown = ', '.join(f'{m.upper()} {_group_estimate(methods[m])}' for m in _METHODS if m in methods)
        if 'liom' in methods and 'nom' in methods:
            shown += f' (LIOM against NOM: {_separation(methods["liom"], methods["nom"])})'
        lines.append(f'k = {count}: {shown}')
    return '<br>'.join(lines)


def _held_out(rows: Rows) -> str:
    parts = []
    for name in _METHODS:
        seen = _values(rows, 'return_mean', method=name, opponent_set='training')
        if seen:
            held = _values(rows, 'return_mean', method=name, opponent_set='held_out')
            parts.append(f'{name.upper()} {estimate(seen)} seen, {estimate(held)} held out')
    verdict = ''
    liom = np.array(_values(rows, 'return_mean', method='liom', opponent_set='held_out'))
    nom = np.array(_values(rows, 'return_mean', method='nom', opponent_set='held_out'))
    if len(liom) > 1 and len(nom) > 1:
        survives = liom.mean() - confidence_interval(liom) > nom.mean() + confidence_interval(nom)
        verdict = (
            f"; LIOM's advantage over NOM held out (LIOM - CI > NOM + CI): {'yes' if survives else 'no'}"
        )
    return '; '.join(parts) + verdict


@dataclass(frozen=True)
class _Analysis:
    """One row of the table per task: what the paper found and how ours is computed."""

    name: str
    paper: Callable[[Task], str]
    file: str
    """The CSV under the analyses directory, ``{env}`` and ``{grid}`` standing for the task's."""
    make: Callable[[Rows], str]
    maker: str
    """What writes the file, ``{grid}`` standing for the task's."""
    envs: tuple[str, ...] = ()
    """The tasks it is made for; empty: all three."""


def _script(analysis: str) -> str:
    return f'`bash results/analyses.sh {analysis}`'


_ANALYSES = (
    _Analysis(
        'Fig 3', lambda t: t.fig3, '{env}_liom_embeddings_probe.csv', _embeddings, _script('embeddings')
    ),
    _Analysis(
        'Fig 4',
        lambda t: 'decreases through time in all tasks',
        '{env}_liom_convergence.csv',
        _convergence,
        _script('convergence'),
    ),
    _Analysis(
        'Fig 5, at 10M',
        lambda t: 'lowest in LBF, whose RL opponents are stochastic',
        '{env}_decoder.csv',
        _decoder_accuracy,
        _script('decoder'),
    ),
    _Analysis(
        'Fig 5, over training',
        lambda t: 'not in the text (asked by the issue: accuracy against training steps)',
        '{grid}_decoder_curve.csv',
        _decoder_curve,
        '`results/ablations/{grid}_decoder_curve.grid`, then `liom curves`',
    ),
    _Analysis(
        'Table 1',
        lambda t: f'decoder {t.table1[0]}, policy {t.table1[1]}; "not significantly altered"',
        '{env}_decoder.csv',
        _decoder_as_opponent,
        _script('decoder'),
    ),
    _Analysis(
        'Fig 6',
        lambda t: t.fig6,
        '{grid}_encoder_inputs.csv',
        _encoder_inputs,
        '`results/ablations/{grid}_encoder_inputs.grid`, then `liom summary --out`',
    ),
    _Analysis(
        'Fig 7',
        lambda t: 'k = 1: all three equal; as k grows NOM falls steeply, FIOM and LIOM slowly',
        '{grid}_opponent_count.csv',
        _opponent_count,
        '`results/ablations/{grid}_opponent_count.grid`, then `liom summary --out`',
        envs=('double_speaker_listener_mpe',),
    ),
    _Analysis(
        'held-out opponents',
        lambda t: '(not in the paper)',
        '{env}_held_out.csv',
        _held_out,
        _script('held-out'),
    ),
)
"""The table's analyses in the paper's order, the held-out opponents (not in the paper) last."""


def render_report(analyses: Path) -> str:
    """The Markdown table of every analysis of every task, computed from the CSVs under ``analyses``."""
    rows: list[tuple[str, str, str, str]] = []
    for analysis in _ANALYSES:
        for task in TASKS:
            if analysis.envs and task.env not in analysis.envs:
                continue
            path = analyses / analysis.file.format(env=task.env, grid=task.grid)
            if path.exists():
                ours = analysis.make(_read(path))
            else:
                ours = f'not yet: `{path.name}` is made by {analysis.maker.format(grid=task.grid)}'
            rows.append((analysis.name, task.label, analysis.paper(task), ours))
    lines = [
        f'Mean +- 95% CI (Student t) over seeds; fewer than {FULL_SEEDS} seeds is a lead. Computed by',
        '`liom report` from the CSVs of `results/analyses/`, which `bash results/analyses.sh` writes.',
        '',
        '| analysis | task | paper | ours |',
        '|---|---|---|---|',
    ]
    lines += [f'| {analysis} | {task} | {paper} | {ours} |' for analysis, task, paper, ours in rows]
    return '\n'.join(lines)


def replace_block(page: str, block: str) -> str:
    """``page`` with the text between its :data:`BEGIN` and :data:`END` lines replaced by ``block``.

    Raises:
        ValueError: The page lacks either line, or has them out of order or more than once.
    """
    lines = page.split('\n')
    begins = [i for i, line in enumerate(lines) if line == BEGIN]
    ends = [i for i, line in enumerate(lines) if line == END]
    if len(begins) != 1 or len(ends) != 1 or begins[0] > ends[0]:
        msg = f'the page needs one line {BEGIN!r} and, after it, one line {END!r}'
        raise ValueError(msg)
    return '\n'.join([*lines[: begins[0] + 1], block, *lines[ends[0] :]])


def _run(arguments: argparse.Namespace) -> int:
    page = arguments.paper.read_text()
    updated = replace_block(page, render_report(arguments.analyses))
    if arguments.check:
        if updated != page:
            print(
                f'{arguments.paper} is not what {arguments.analyses} gives: run liom report', file=sys.stderr
            )
            return 1
        print(f'{arguments.paper} is up to date')
        return 0
    if updated != page:
        arguments.paper.write_text(updated)
    print(f'wrote {arguments.paper}' if updated != page else f'{arguments.paper} is up to date')
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom report``."""
    parser = commands.add_parser(
        'report', help="regenerate the analyses' table of results/paper.md from results/analyses/"
    )
    parser.add_argument(
        '--analyses', type=Path, default=Path('results/analyses'), help='directory of the analyses CSVs'
    )
    parser.add_argument(
        '--paper', type=Path, default=Path('results/paper.md'), help='the page holding the table'
    )
    parser.add_argument(
        '--check', action='store_true', help='write nothing; fail if the page is not what the CSVs give'
    )
    parser.set_defaults(run=_run)
