"""``liom evaluate``: trained runs played afresh, on as many episodes as asked, sampled or greedy.

A run's own ``evaluation.csv`` holds 100 episodes per evaluation, too few to tell a policy's
level within half a return point. This command loads each run's ``checkpoint.npz`` (so FIOM,
which has no execution checkpoint, is evaluated too), plays ``--episodes`` episodes by the paper's
protocol (:func:`~liom_trainer.evaluation.evaluate`), and with ``--greedy`` also plays the same
episodes with each state's most probable action, which separates what the policy knows from
the noise of sampling it. For methods with an encoder it also reports the size of the embedding
mean mu(z) the policy reads, over every state played: an encoder whose means drift far from the
prior N(0, I) feeds the actor-critic inputs many times their usual scale. With ``--per-opponent``
it also splits each evaluation by the opponent that played each episode, with that opponent's own
return beside the controlled agent's (the paper's Table 1 reports the opponent's).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from liom_env_node.arena import Arena
from liom_env_node.environments import OPPONENT_SETS, EnvironmentSpec, load_environment
from liom_trainer.checkpoint import load_training_checkpoint, read_checkpoint_config
from liom_trainer.config import TrainConfig
from liom_trainer.evaluation import Evaluation, evaluate
from liom_trainer.learner import Learner
from liom_trainer.methods import method
from liom_trainer.statistics import confidence_interval, format_estimate
from liom_trainer.training import build_arena, build_learner

__all__ = [
    'LoadedRun',
    'RunEvaluation',
    'add_parser',
    'evaluate_run',
    'format_evaluations',
    'format_per_opponent',
    'load_run',
]


@dataclass(frozen=True)
class RunEvaluation:
    """One run's checkpoint evaluated with one way of choosing actions."""

    run: Path
    env: str
    method: str
    step: int
    greedy: bool
    result: Evaluation

    @property
    def actions(self) -> str:
        """How actions were chosen: 'greedy' or 'sampled'."""
        return 'greedy' if self.greedy else 'sampled'

    @property
    def embedding_norm(self) -> float:
        """Mean Euclidean norm of mu(z) over the states played; NaN without an encoder."""
        kept = self.result.embeddings
        return float('nan') if kept is None else float(np.linalg.norm(kept.mean, axis=1).mean())

    @property
    def embedding_peak(self) -> float:
        """Largest |component| of mu(z) over the states played; NaN without an encoder."""
        kept = self.result.embeddings
        return float('nan') if kept is None else float(np.abs(kept.mean).max())


def evaluate_run(
    run: Path,
    episodes: int,
    seed: int,
    greedy: bool = False,
    also_greedy: bool = False,
    opponent_set: str | None = None,
) -> list[RunEvaluation]:
    """Evaluate the checkpoint of ``run`` on ``episodes`` episodes reset with ``seed``.

    The same ``seed`` gives the same initial states and opponents for every run of one environment.
    One evaluation, sampled or ``greedy``; with ``also_greedy`` the sampled one and then the greedy
    one on the same episodes, from one load of the checkpoint. ``opponent_set`` plays another of
    the environment's opponent sets than the run trained against (``held_out``).

    Raises:
        ArchiveError: ``run`` has no readable ``checkpoint.npz``.
        ValueError: ``episodes`` is below 2.
    """
    if episodes < 2:
        msg = f'episodes must be at least 2 (a confidence interval needs two), got {episodes}'
        raise ValueError(msg)
    loaded = load_run(run)
    config = loaded.config
    evaluations = []
    for mode in (False, True) if also_greedy else (greedy,):
        arena = loaded.arena(episodes, seed, opponent_set)
        result = evaluate(
            arena, loaded.learner.model, method(config.method), seed, keep_embeddings=True, greedy=mode
        )
        evaluations.append(RunEvaluation(run, config.env, config.method, loaded.step, mode, result))
    return evaluations


@dataclass(frozen=True)
class LoadedRun:
    """A run's networks as its ``checkpoint.npz`` left them, with what it trained on."""

    run: Path
    config: TrainConfig
    spec: EnvironmentSpec
    learner: Learner
    step: int
    """Environment steps the checkpoint was trained for."""

    def arena(self, copies: int, seed: int, opponent_set: str | None = None) -> Arena:
        """``copies`` copies of the run's environment against its opponents, seeded with ``seed``.

        ``opponent_set`` names another of the environment's opponent sets than the run's own.

        Raises:
            ValueError: The environment has no such set.
        """
        config = self.config if opponent_set is None else replace(self.config, opponent_set=opponent_set)
        return build_arena(config, self.spec, copies, seed)


def load_run(run: Path) -> LoadedRun:
    """Load ``run/checkpoint.npz`` into fresh networks of the run's configuration.

    Raises:
        ArchiveError: ``run`` has no readable ``checkpoint.npz``.
    """
    path = run / 'checkpoint.npz'
    config = read_checkpoint_config(path)
    spec = load_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    progress = load_training_checkpoint(path, learner)
    return LoadedRun(run, config, spec, learner, progress.step)


def format_evaluations(evaluations: list[RunEvaluation]) -> str:
    """A Markdown table, one row per evaluation: return mean +- 95% CI over episodes."""
    lines = [
        '| run | env | method | step | actions | episodes | return (mean +- 95% CI) | entropy '
        '| deterministic share | mean norm of mu(z) | largest mu(z) component |',
        '|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|',
    ]
    for e in evaluations:
        r = e.result
        lines.append(
            f'| {e.run} | {e.env} | {e.method} | {e.step:,} | {e.actions} '
            f'| {len(r.returns):,} | {format_estimate(r.mean, r.ci95)} | {r.entropy:.3f} '
            f'| {r.deterministic_share:.3f} | {e.embedding_norm:.2f} | {e.embedding_peak:.2f} |'
        )
    return '\n'.join(lines)


def format_per_opponent(evaluations: list[RunEvaluation]) -> str:
    """A Markdown table, one row per evaluation and opponent that played in it.

    Each row gives the episodes that opponent played, the controlled agent's return and the
    opponent's own return over them (mean +- 95% CI over those episodes; an opponent that played
    a single episode has no interval, shown as nan).
    """
    lines = [
        "| run | actions | opponent | episodes | return (mean +- 95% CI) | opponent's return |",
        '|---|---|---:|---:|---:|---:|',
    ]
    for e in evaluations:
        r = e.result
        for opponent in np.unique(r.opponent_ids):
            played = r.opponent_ids == opponent
            own, theirs = r.returns[played], r.opponent_returns[played]
            lines.append(
                f'| {e.run} | {e.actions} | {opponent} | {played.sum():,} '
                f'| {own.mean():.3f} +- {float(confidence_interval(own)):.3f} '
                f'| {theirs.mean():.3f} +- {float(confidence_interval(theirs)):.3f} |'
            )
    return '\n'.join(lines)


def _run(arguments: argparse.Namespace) -> int:
    evaluations = []
    for run in arguments.runs:
        evaluations += evaluate_run(
            run,
            arguments.episodes,
            arguments.seed,
            also_greedy=arguments.greedy,
            opponent_set=arguments.opponent_set,
        )
    print(format_evaluations(evaluations))
    if arguments.per_opponent:
        print()
        print(format_per_opponent(evaluations))
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom evaluate``."""
    parser = commands.add_parser(
        'evaluate', help="play trained runs' checkpoints on many episodes, sampled and optionally greedy"
    )
    parser.add_argument('runs', type=Path, nargs='+', help='run directories holding checkpoint.npz')
    parser.add_argument('--episodes', type=int, default=1000, help='episodes per run (default 1000)')
    parser.add_argument(
        '--seed', type=int, default=0, help='seed of the initial states, opponents and sampling (default 0)'
    )
    parser.add_argument(
        '--greedy',
        action='store_true',
        help="also play each state's most probable action, on the same episodes",
    )
    parser.add_argument(
        '--opponent-set',
        choices=OPPONENT_SETS,
        default=None,
        help="play this opponent set instead of the run's own (held_out: opponents no training run meets)",
    )
    parser.add_argument(
        '--per-opponent',
        action='store_true',
        help="also split each evaluation by opponent, with the opponent's own return",
    )
    parser.set_defaults(run=_run)
