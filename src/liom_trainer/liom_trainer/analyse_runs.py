"""``liom analyse``: the paper's Fig. 3, 4, 5 and Table 1 from trained runs' checkpoints.

Each analysis plays every run's checkpoint afresh by the evaluation protocol (opponents drawn
uniformly, the embedding mean fed to the policy, sampled actions), groups the runs by
environment and method, and writes a CSV and a PNG per group under ``--out``:

* ``embeddings``: ``<env>_<method>_embeddings.csv`` (mu(z_20) of every episode on its run's first
  two principal components) and ``..._probe.csv`` (linear-probe accuracy of the opponent's id and
  private colour per seed), the PNG of the first seed;
* ``convergence``: ``<env>_<method>_convergence.csv``, ||mu(z_t) - mu(z_25)|| against t, mean and
  95% CI over seeds;
* ``decoder``: ``<env>_decoder.csv``, per run the decoder's action accuracy at the 20th step and
  the opponent's return with the decoder acting for it and with its own policy, on the same
  episodes;
* ``held-out``: ``<env>_held_out.csv``, per run the return (and the decoder's accuracy) against
  the training opponents and against the environment's held-out set, which no run trained with.
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from liom_env_node.environments import OPPONENT_SETS
from liom_trainer import analysis_figures
from liom_trainer.analyses import (
    LAST_STEP,
    PAPER_STEP,
    convergence_distances,
    decoder_accuracy,
    embedding_probes,
    private_labels,
    states_at,
)
from liom_trainer.decoder_opponent import evaluate_decoder_as_opponent
from liom_trainer.evaluate_runs import LoadedRun, load_run
from liom_trainer.evaluation import Evaluation, EvaluationEmbeddings, evaluate
from liom_trainer.linear_probe import ProbeScore
from liom_trainer.methods import method
from liom_trainer.projection import principal_components
from liom_trainer.statistics import confidence_interval, format_mean

__all__ = [
    'add_parser',
    'analyse_convergence',
    'analyse_decoder',
    'analyse_embeddings',
    'analyse_held_out',
    'group_runs',
]

Group = tuple[str, str, list[LoadedRun]]
"""(environment, method, its runs by seed)."""
_Summary = TypeVar('_Summary')
"""One method's figures as an analysis draws them."""
HeldOutSummary = tuple[str, dict[str, list[float]], dict[str, list[float]]]
"""(method, per opponent set its seeds' returns, and their decoder accuracies)."""


def group_runs(runs: Sequence[Path]) -> list[Group]:
    """Load each run's checkpoint; group them by (environment, method), each group by seed.

    Raises:
        ArchiveError: A run has no readable ``checkpoint.npz``.
    """
    groups: dict[tuple[str, str], list[LoadedRun]] = {}
    for run in runs:
        loaded = load_run(run)
        groups.setdefault((loaded.config.env, loaded.config.method), []).append(loaded)
    return [(env, name, sorted(found, key=lambda r: r.config.seed)) for (env, name), found in groups.items()]


def _played(loaded: LoadedRun, episodes: int, seed: int) -> tuple[Evaluation, EvaluationEmbeddings]:
    arena = loaded.arena(episodes, seed)
    result = evaluate(arena, loaded.learner.model, method(loaded.config.method), seed, keep_embeddings=True)
    if result.embeddings is None:
        msg = f'{loaded.run}: a {loaded.config.method!r} model has no encoder, so no embeddings to analyse'
        raise ValueError(msg)
    return result, result.embeddings


def _write(path: Path, header: list[str], rows: list[list[object]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open('w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows(rows)


def _write_per_environment(
    out: Path,
    analysis: str,
    header: list[str],
    rows: dict[str, list[list[object]]],
    draw: Callable[[Path, Sequence[_Summary], str], None],
    summary: dict[str, list[_Summary]],
) -> list[Path]:
    """Write ``<env>_<analysis>.csv`` of each environment's rows and ``draw`` its summary beside it."""
    written = []
    for env, env_rows in rows.items():
        stem = out / f'{env}_{analysis}'
        _write(stem.with_suffix('.csv'), header, env_rows)
        draw(stem.with_suffix('.png'), summary[env], env)
        written += [stem.with_suffix('.csv'), stem.with_suffix('.png')]
    return written


def _estimate(values: Sequence[float]) -> str:
    array = np.asarray(values, np.float64)
    return f'{array.mean():.3f} (one seed)' if len(array) < 2 else format_mean(array)


def analyse_embeddings(groups: list[Group], episodes: int, seed: int, out: Path) -> list[Path]:
    """Fig. 3 and its probes for every group; returns the files written."""
    written = []
    for env, name, runs in groups:
        points: list[list[object]] = []
        probes: list[list[object]] = []
        scored: dict[str, list[ProbeScore]] = {'opponent_id': [], 'private': []}
        figure: tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64] | None, list[str]] | None = (
            None
        )
        for loaded in runs:
            _, kept = _played(loaded, episodes, seed)
            rows = states_at(kept, PAPER_STEP)
            columns = loaded.spec.opponent_private
            private = None if columns is None else private_labels(kept, columns)[rows]
            projection = principal_components(kept.mean[rows])
            coordinates = projection.apply(kept.mean[rows])
            for i, row in enumerate(rows):
                label = '' if private is None else int(private[i])
                episode, opponent = int(kept.episode[row]), int(kept.opponent_id[row])
                points.append(
                    [loaded.config.seed, episode, opponent, label, *(f'{c:.5f}' for c in coordinates[i])]
                )
            scores = embedding_probes(kept, PAPER_STEP, columns, seed)
            for label_name, score in (('opponent_id', scores.opponent_id), ('private', scores.private)):
                if score is not None:
                    scored[label_name].append(score)
                    probes.append(
                        [
                            loaded.config.seed,
                            label_name,
                            f'{score.accuracy:.4f}',
                            f'{score.chance:.4f}',
                            score.classes,
                            score.held_out,
                        ]
                    )
            if figure is None:
                labels = [projection.axis_label(i) for i in range(coordinates.shape[1])]
                figure = (coordinates, kept.opponent_id[rows], private, labels)
        stem = out / f'{env}_{name}_embeddings'
        _write(
            stem.with_suffix('.csv'),
            ['seed', 'episode', 'opponent_id', 'private', 'pc1', 'pc2'],
            points,
        )
        _write(
            out / f'{env}_{name}_embeddings_probe.csv',
            ['seed', 'label', 'held_out_accuracy', 'chance', 'classes', 'held_out_rows'],
            probes,
        )
        assert figure is not None
        title = f'{env}, {name.upper()} seed {runs[0].config.seed}: mu(z) at step {PAPER_STEP}'
        analysis_figures.draw_embeddings(stem.with_suffix('.png'), *figure, title)
        written += [
            stem.with_suffix('.csv'),
            out / f'{env}_{name}_embeddings_probe.csv',
            stem.with_suffix('.png'),
        ]
        for label_name, label_scores in scored.items():
            if label_scores:
                accuracy = [score.accuracy for score in label_scores]
                chance = np.mean([score.chance for score in label_scores])
                print(
                    f'{env} {name}: probe of {label_name} from mu(z_{PAPER_STEP}), held-out accuracy '
                    f'{_estimate(accuracy)} over {len(accuracy)} seeds (chance {chance:.3f})'
                )
    return written


def analyse_convergence(groups: list[Group], episodes: int, seed: int, out: Path) -> list[Path]:
    """Fig. 4 for every group: the distance to mu(z_25) against t, per seed and over seeds."""
    written = []
    for env, name, runs in groups:
        per_seed = []
        kept_episodes = []
        for loaded in runs:
            distances = convergence_distances(_played(loaded, episodes, seed)[1], LAST_STEP)
            per_seed.append(distances.mean(axis=0))
            kept_episodes.append(len(distances))
        curves = np.stack(per_seed)
        mean, half = curves.mean(axis=0), confidence_interval(curves)
        rows: list[list[object]] = []
        for t in range(LAST_STEP):
            low, high = mean[t] - half[t], mean[t] + half[t]
            seeds = (f'{c:.5f}' for c in curves[:, t])
            rows.append([t + 1, len(runs), f'{mean[t]:.5f}', f'{low:.5f}', f'{high:.5f}', *seeds])
        stem = out / f'{env}_{name}_convergence'
        seed_columns = [f'seed{r.config.seed}' for r in runs]
        _write(
            stem.with_suffix('.csv'), ['step', 'seeds', 'mean', 'ci95_low', 'ci95_high', *seed_columns], rows
        )
        analysis_figures.draw_convergence(
            stem.with_suffix('.png'),
            curves,
            f'{env}, {name.upper()}: {len(runs)} seeds, {min(kept_episodes):,}+ episodes each',
        )
        written += [stem.with_suffix('.csv'), stem.with_suffix('.png')]
        print(
            f'{env} {name}: ||mu(z_t) - mu(z_{LAST_STEP})|| at t=1 {mean[0]:.3f}, t=10 {mean[9]:.3f}, '
            f't=20 {mean[19]:.3f} (mean of {len(runs)} seeds)'
        )
    return written


def analyse_decoder(groups: list[Group], episodes: int, seed: int, out: Path) -> list[Path]:
    """Fig. 5 at the checkpoint and Table 1 for every group with a decoder, one CSV per environment."""
    by_env: dict[str, list[list[object]]] = {}
    summary: dict[str, list[tuple[str, list[float], list[float], list[float]]]] = {}
    for env, name, runs in groups:
        accuracy, with_decoder, with_policy = [], [], []
        for loaded in runs:
            decoder = loaded.learner.decoder
            if decoder is None:
                msg = f'{loaded.run}: a {name!r} model has no decoder'
                raise ValueError(msg)
            real, kept = _played(loaded, episodes, seed)
            share, per_component = decoder_accuracy(kept, decoder, PAPER_STEP, seed)
            played = evaluate_decoder_as_opponent(
                loaded.arena(episodes, seed), loaded.learner.model, decoder, method(name), seed
            )
            accuracy.append(share)
            with_decoder.append(float(played.opponent_returns.mean()))
            with_policy.append(float(real.opponent_returns.mean()))
            by_env.setdefault(env, []).append(
                [
                    name,
                    loaded.config.seed,
                    loaded.step,
                    f'{share:.4f}',
                    ' '.join(f'{c:.4f}' for c in per_component),
                    len(states_at(kept, PAPER_STEP)),
                    episodes,
                    f'{with_decoder[-1]:.4f}',
                    f'{with_policy[-1]:.4f}',
                ]
            )
        summary.setdefault(env, []).append((name, accuracy, with_decoder, with_policy))
        print(
            f'{env} {name}: decoder action accuracy at step {PAPER_STEP} {_estimate(accuracy)}; '
            f"opponent's return with the decoder {_estimate(with_decoder)}, "
            f'with its policy {_estimate(with_policy)} ({len(runs)} seeds x {episodes:,} episodes)'
        )
    header = [
        'method',
        'seed',
        'trained_steps',
        'action_accuracy',
        'accuracy_per_component',
        'states_scored',
        'episodes',
        'opponent_return_decoder',
        'opponent_return_policy',
    ]
    return _write_per_environment(out, 'decoder', header, by_env, analysis_figures.draw_decoder, summary)


def analyse_held_out(groups: list[Group], episodes: int, seed: int, out: Path) -> list[Path]:
    """Every run against its training opponents and against the held-out set, one CSV per environment.

    Both sets are played with the same ``seed``, so the initial states and the draws of opponent
    ids are the same; only who the opponents are differs.
    """
    by_env: dict[str, list[list[object]]] = {}
    summary: dict[str, list[HeldOutSummary]] = {}
    for env, name, runs in groups:
        returns: dict[str, list[float]] = {opponent_set: [] for opponent_set in OPPONENT_SETS}
        accuracy: dict[str, list[float]] = {opponent_set: [] for opponent_set in OPPONENT_SETS}
        for loaded in runs:
            decoder = loaded.learner.decoder
            for opponent_set in OPPONENT_SETS:
                arena = loaded.arena(episodes, seed, opponent_set)
                result = evaluate(
                    arena, loaded.learner.model, method(name), seed, keep_embeddings=decoder is not None
                )
                share = float('nan')
                if decoder is not None and result.embeddings is not None:
                    share = decoder_accuracy(result.embeddings, decoder, PAPER_STEP, seed)[0]
                    accuracy[opponent_set].append(share)
                returns[opponent_set].append(result.mean)
                by_env.setdefault(env, []).append(
                    [name, loaded.config.seed, opponent_set, episodes, f'{result.mean:.4f}', f'{share:.4f}']
                )
        summary.setdefault(env, []).append((name, returns, accuracy))
        decoded = ''
        if accuracy['training']:
            decoded = (
                f'; decoder accuracy {_estimate(accuracy["training"])} vs {_estimate(accuracy["held_out"])}'
            )
        print(
            f'{env} {name}: return against the training opponents {_estimate(returns["training"])}, '
            f'against the held-out ones {_estimate(returns["held_out"])}{decoded} '
            f'({len(runs)} seeds x {episodes:,} episodes)'
        )
    header = ['method', 'seed', 'opponent_set', 'episodes', 'return_mean', 'decoder_accuracy']
    return _write_per_environment(out, 'held_out', header, by_env, analysis_figures.draw_held_out, summary)


_ANALYSES: dict[str, tuple[Callable[[list[Group], int, int, Path], list[Path]], int, str]] = {
    'embeddings': (
        analyse_embeddings,
        1000,
        'Fig. 3: mu(z) at step 20 on two principal components, linear probes',
    ),
    'convergence': (analyse_convergence, 1000, 'Fig. 4: distance of mu(z_t) to mu(z_25) against t'),
    'decoder': (analyse_decoder, 5000, 'Fig. 5 and Table 1: decoder accuracy, the decoder as the opponent'),
    'held-out': (
        analyse_held_out,
        1000,
        'return and decoder accuracy against training vs held-out opponents',
    ),
}


def _run(arguments: argparse.Namespace) -> int:
    analyse, default_episodes, _ = _ANALYSES[arguments.analysis]
    episodes = arguments.episodes or default_episodes
    if episodes < 10:
        msg = f'--episodes must be at least 10 (a probe needs held-out rows), got {episodes}'
        raise ValueError(msg)
    for path in analyse(group_runs(arguments.runs), episodes, arguments.seed, arguments.out):
        print(f'wrote {path}')
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom analyse``."""
    parser = commands.add_parser('analyse', help="the paper's analyses of trained runs (Fig. 3-5, Table 1)")
    parser.add_argument(
        'analysis',
        choices=sorted(_ANALYSES),
        help='; '.join(f'{name}: {help_text}' for name, (_, _, help_text) in sorted(_ANALYSES.items())),
    )
    parser.add_argument('runs', type=Path, nargs='+', help='run directories holding checkpoint.npz')
    parser.add_argument(
        '--episodes',
        type=int,
        default=0,
        help='episodes per run (default: 1000, and 5000 for decoder as the paper used)',
    )
    parser.add_argument('--seed', type=int, default=0, help='seed of the evaluation episodes (default 0)')
    parser.add_argument(
        '--out', type=Path, default=Path('results/analyses'), help='directory of the CSVs and PNGs'
    )
    parser.set_defaults(run=_run)
