"""The PNGs of ``liom analyse``: labelled axes, a legend, and 95% CI where the paper has them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from liom_trainer.embedding_view import opponent_colour
from liom_trainer.statistics import confidence_interval

__all__ = [
    'PRIVATE_COLOURS',
    'draw_convergence',
    'draw_decoder',
    'draw_embeddings',
    'draw_groups',
    'draw_held_out',
]

PRIVATE_COLOURS = ('tab:red', 'tab:green', 'tab:blue')
"""The speaker-listener tasks' landmark colours, in the order of their one-hot."""


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use('Agg')
    from matplotlib import pyplot

    return pyplot


def _save(figure: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=150)
    _pyplot().close(figure)


def draw_embeddings(
    path: Path,
    coordinates: NDArray[np.float64],
    opponent_ids: NDArray[np.int64],
    private: NDArray[np.int64] | None,
    axis_labels: list[str],
    title: str,
) -> None:
    """Fig. 3: one point per episode, coloured by opponent and (if given) by the private colour."""
    pyplot = _pyplot()
    panels = 1 if private is None else 2
    figure, axes = pyplot.subplots(1, panels, figsize=(5.2 * panels, 4.4), squeeze=False)
    y = coordinates[:, 1] if coordinates.shape[1] > 1 else np.zeros(len(coordinates))
    by_opponent = axes[0, 0]
    for opponent in np.unique(opponent_ids):
        chosen = opponent_ids == opponent
        by_opponent.scatter(
            coordinates[chosen, 0],
            y[chosen],
            s=6,
            color=opponent_colour(int(opponent)),
            label=f'opponent {opponent}',
        )
    by_opponent.set_title('by opponent', fontsize='medium')
    by_opponent.legend(fontsize='x-small', markerscale=2, ncol=2)
    if private is not None:
        by_colour = axes[0, 1]
        for label in np.unique(private):
            chosen = private == label
            colour = PRIVATE_COLOURS[int(label)] if label < len(PRIVATE_COLOURS) else None
            name = str(label) if colour is None else colour.removeprefix('tab:')
            by_colour.scatter(
                coordinates[chosen, 0],
                y[chosen],
                s=6,
                color=colour,
                label=name,
            )
        by_colour.set_title('by the colour only the opponent sees', fontsize='medium')
        by_colour.legend(fontsize='x-small', markerscale=2)
    for axis in axes[0]:
        axis.set_xlabel(axis_labels[0])
        axis.set_ylabel(axis_labels[1] if len(axis_labels) > 1 else '(one component)')
        axis.grid(alpha=0.3)
    figure.suptitle(title, fontsize='medium')
    _save(figure, path)


def draw_convergence(path: Path, curves: NDArray[np.float64], title: str) -> None:
    """Fig. 4: distance to the last embedding against t, mean over seeds with its 95% CI."""
    pyplot = _pyplot()
    figure, axis = pyplot.subplots(figsize=(6.0, 4.0))
    steps = np.arange(1, curves.shape[1] + 1)
    mean = curves.mean(axis=0)
    (line,) = axis.plot(steps, mean, linewidth=1.8, label=f'mean of {len(curves)} seeds, 95% CI')
    if len(curves) > 1:
        half = confidence_interval(curves)
        axis.fill_between(steps, mean - half, mean + half, color=line.get_color(), alpha=0.2, linewidth=0)
    for seed_curve in curves:
        axis.plot(steps, seed_curve, color=line.get_color(), linewidth=0.6, alpha=0.45)
    axis.set_xlabel('step t of the episode (thin lines: single seeds)')
    axis.set_ylabel(f'||mu(z_t) - mu(z_{curves.shape[1]})||')
    axis.set_title(title, fontsize='medium')
    axis.grid(alpha=0.3)
    axis.legend(fontsize='small')
    _save(figure, path)


def draw_decoder(
    path: Path, methods: Sequence[tuple[str, list[float], list[float], list[float]]], env: str
) -> None:
    """Fig. 5 and Table 1: accuracy per method; the opponent's return, decoder vs its policy."""
    pyplot = _pyplot()
    figure, (accuracy_axis, return_axis) = pyplot.subplots(1, 2, figsize=(9.0, 4.0))

    def bar(axis: Any, x: float, values: list[float], label: str, colour: str) -> None:
        # Returns are negative in the particle tasks: a marker with its interval reads better
        # there than a bar hanging from zero.
        array = np.asarray(values, np.float64)
        error = float(confidence_interval(array)) if len(array) > 1 else 0.0
        if axis is accuracy_axis:
            axis.bar(x, array.mean(), width=0.35, yerr=error, capsize=4, color=colour, label=label)
        else:
            axis.errorbar(x, array.mean(), yerr=error, fmt='o', capsize=4, color=colour, label=label)

    names = [name.upper() for name, *_ in methods]
    for i, (_, accuracy, with_decoder, with_policy) in enumerate(methods):
        bar(accuracy_axis, i, accuracy, names[i] if i == 0 else '_', 'tab:blue')
        bar(return_axis, i - 0.18, with_decoder, 'decoder acts' if i == 0 else '_', 'tab:orange')
        bar(return_axis, i + 0.18, with_policy, 'its own policy acts' if i == 0 else '_', 'tab:gray')
    for axis in (accuracy_axis, return_axis):
        axis.set_xticks(range(len(names)), names)
        axis.grid(alpha=0.3, axis='y')
    accuracy_axis.set_ylim(0, 1)
    accuracy_axis.set_ylabel('action prediction accuracy at step 20')
    accuracy_axis.set_title('decoder accuracy (95% CI over seeds)', fontsize='medium')
    return_axis.set_ylabel("opponent's episodic return")
    return_axis.set_title("the opponent's return (95% CI over seeds)", fontsize='medium')
    return_axis.legend(fontsize='small')
    figure.suptitle(env, fontsize='medium')
    _save(figure, path)


def draw_held_out(
    path: Path,
    methods: Sequence[tuple[str, dict[str, list[float]], dict[str, list[float]]]],
    env: str,
) -> None:
    """Return and decoder accuracy per method, against the training opponents and the held-out ones."""
    pyplot = _pyplot()
    figure, (return_axis, accuracy_axis) = pyplot.subplots(1, 2, figsize=(9.0, 4.0))
    names = [name.upper() for name, *_ in methods]
    for i, (_, returns, accuracy) in enumerate(methods):
        for offset, opponent_set, colour in (
            (-0.15, 'training', 'tab:blue'),
            (0.15, 'held_out', 'tab:orange'),
        ):
            label = (
                ('training opponents' if opponent_set == 'training' else 'held-out opponents')
                if i == 0
                else '_'
            )
            for axis, values in (
                (return_axis, returns[opponent_set]),
                (accuracy_axis, accuracy[opponent_set]),
            ):
                if not values:
                    continue
                array = np.asarray(values, np.float64)
                error = float(confidence_interval(array)) if len(array) > 1 else 0.0
                axis.errorbar(
                    i + offset, array.mean(), yerr=error, fmt='o', capsize=4, color=colour, label=label
                )
    for axis in (return_axis, accuracy_axis):
        axis.set_xticks(range(len(names)), names)
        axis.grid(alpha=0.3, axis='y')
    return_axis.set_ylabel('evaluation return')
    return_axis.set_title('return (95% CI over seeds)', fontsize='medium')
    return_axis.legend(fontsize='small')
    accuracy_axis.set_ylim(0, 1)
    accuracy_axis.set_ylabel('decoder action accuracy at step 20')
    accuracy_axis.set_title('decoder accuracy (methods with a decoder)', fontsize='medium')
    figure.suptitle(f'{env}: opponents met in training vs held out', fontsize='medium')
    _save(figure, path)


def draw_groups(
    path: Path,
    groups: Sequence[tuple[str, float, float, Sequence[float]]],
    windows: Sequence[int],
    title: str,
) -> None:
    """Each group's return (name, mean, 95% CI, per seed) as a point with its interval and its seeds.

    ``windows``: how many last evaluations each seed's return averages (``liom summary --window``).
    """
    pyplot = _pyplot()
    figure, axis = pyplot.subplots(figsize=(max(6.0, 1.1 * len(groups) + 2.0), 4.4))
    averaged = '/'.join(map(str, windows))
    for k, (_, mean, ci95, per_seed) in enumerate(groups):
        error = 0.0 if np.isnan(ci95) else ci95
        first = k == 0
        axis.errorbar(
            k,
            mean,
            yerr=error,
            fmt='o',
            capsize=5,
            color='tab:blue',
            label='mean, 95% CI over seeds' if first else '_',
        )
        axis.scatter(
            [k] * len(per_seed),
            per_seed,
            s=10,
            color='tab:gray',
            alpha=0.7,
            zorder=3,
            label=f'one seed: the mean of its last {averaged} evaluations' if first else '_',
        )
    labels = [
        f'{name}\n({len(per_seed)} seed{"s" if len(per_seed) != 1 else ""})'
        for name, _, _, per_seed in groups
    ]
    axis.set_xticks(range(len(groups)), labels, rotation=20, ha='right')
    axis.set_ylabel('evaluation return')
    axis.set_title(title, fontsize='small')
    axis.legend(fontsize='small', loc='best')
    axis.grid(alpha=0.3, axis='y')
    _save(figure, path)
