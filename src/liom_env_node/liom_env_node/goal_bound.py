"""The best return a listener can collect: a ceiling that the physics, not learning, sets.

Speaker-listener's listener is one point mass, rewarded every step by minus the cost of its
distance to the goal landmark. Even a listener told its goal cannot reach the goal at once:
it starts at rest, one movement accelerates it along one axis, and the distance it still has to
cover is paid at every step. :func:`best_plans` searches, per episode, the movement sequence
with the highest return (a beam search over the five movements, ranked by the return so far
plus the next step's cost when coasting). Widening the beam from 16 to 64 changes no figure that
:func:`listener_bounds` reports, so the search finds the optimum or very nearly.

:func:`listener_bounds` plays it on the environment's own initial states for two kinds of
knowledge:

* **informed**: the goal is known before the first move, as FIOM's encoder knows it (the
  speaker's observation is the goal colour);
* **after the first move**: the first movement is chosen on the landmark positions alone, the
  best on average over the three possible goals, and the goal is known from the second step on.
  That is all LIOM's inputs can tell it: its first observation carries no message and no reward
  yet, while the first reward pins the goal down (one landmark lies at that distance).

Both are upper bounds on what the respective method can return, up to the search's optimality.
The initial states are those an :class:`~liom_env_node.arena.Arena` of as many copies plays after
``reset(seed)``: ``liom bound`` and ``liom evaluate`` with the same ``--episodes`` and ``--seed``
play the same states.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_env_node.arena import Arena
from liom_env_node.message_maps import speaker_listener_opponents
from liom_env_node.opponents import OpponentSet
from liom_env_node.particles import (
    GOAL_COSTS,
    HORIZON,
    INTEGRATIONS,
    MOVEMENTS,
    ParticleState,
    check_goal_cost,
    check_integration,
    goal_cost,
    integrate,
    movement_force,
)
from liom_env_node.speaker_listener_batched import BatchedSpeakerListener

__all__ = [
    'DEFAULT_BEAM',
    'BestPlans',
    'ListenerBounds',
    'add_parser',
    'best_plans',
    'format_bounds',
    'listener_bounds',
    'speaker_listener_starts',
]

DEFAULT_BEAM = 16
"""Movement sequences kept per episode at every step of the search."""

_LISTENER = 1


@dataclass(frozen=True)
class BestPlans:
    """The best movement sequence found for each episode, and its return."""

    returns: NDArray[np.float64]
    """Shape (episodes,)."""
    actions: NDArray[np.int64]
    """Movement indices into :data:`~liom_env_node.particles.MOVEMENTS`, shape (episodes, steps)."""


def best_plans(
    offset: NDArray[np.float64],
    velocity: NDArray[np.float64],
    steps: int,
    integration: str = 'mpe2',
    cost: str = 'squared',
    beam: int = DEFAULT_BEAM,
) -> BestPlans:
    """Search the best ``steps`` movements for particles at ``offset`` from their goals.

    ``offset`` is each particle's position minus its goal's and ``velocity`` its velocity, both of
    shape (episodes, 2). Every step's reward is minus ``cost`` of the offset after the step, as in
    the particle environments.

    Raises:
        ValueError: An unknown ``integration`` or ``cost``, a non-positive ``beam`` or ``steps``,
            or arrays of another shape.
    """
    check_goal_cost(cost)
    check_integration(integration)
    if beam < 1 or steps < 1:
        msg = f'beam ({beam}) and steps ({steps}) must be positive'
        raise ValueError(msg)
    offset = np.asarray(offset, np.float64)
    velocity = np.asarray(velocity, np.float64)
    if offset.ndim != 2 or offset.shape[1] != 2 or velocity.shape != offset.shape:
        msg = f'offset {offset.shape} and velocity {velocity.shape} must both be (episodes, 2)'
        raise ValueError(msg)
    episodes, moves = len(offset), len(MOVEMENTS)
    force = movement_force(np.arange(moves))
    position, speed = offset[:, None, :].copy(), velocity[:, None, :].copy()
    score = np.zeros((episodes, 1))
    plan = np.zeros((episodes, 1, 0), np.int64)
    rows = np.arange(episodes)[:, None]
    for _ in range(steps):
        width = position.shape[1]
        # Every kept sequence, extended by each movement: (episodes, width, moves, 2).
        next_position = np.repeat(position[:, :, None, :], moves, axis=2)
        next_speed = np.repeat(speed[:, :, None, :], moves, axis=2)
        integrate(next_position, next_speed, np.broadcast_to(force, next_speed.shape), integration)
        next_score = score[:, :, None] - goal_cost(next_position, cost)
        coast_position, coast_speed = next_position.copy(), next_speed.copy()
        integrate(coast_position, coast_speed, np.zeros_like(coast_speed), integration)
        rank = (next_score - goal_cost(coast_position, cost)).reshape(episodes, width * moves)
        keep = np.argsort(-rank, axis=1, kind='stable')[:, : min(beam, width * moves)]
        parent, move = np.divmod(keep, moves)
        position = next_position.reshape(episodes, -1, 2)[rows, keep]
        speed = next_speed.reshape(episodes, -1, 2)[rows, keep]
        score = next_score.reshape(episodes, -1)[rows, keep]
        plan = np.concatenate([plan[rows, parent], move[:, :, None].astype(np.int64)], axis=2)
    best = score.argmax(axis=1)[:, None]
    return BestPlans(score[rows, best][:, 0], plan[rows, best][:, 0])


@dataclass(frozen=True)
class ListenerBounds:
    """Per-episode ceilings on speaker-listener's return, for one integration order and cost."""

    integration: str
    cost: str
    informed: NDArray[np.float64]
    """Best return with the goal known before the first move (FIOM's knowledge)."""
    after_first_move: NDArray[np.float64]
    """Best return with the first move made blind and the goal known after it (LIOM's)."""


def speaker_listener_starts(episodes: int, seed: int) -> ParticleState:
    """The initial states of an arena of ``episodes`` speaker-listener copies reset with ``seed``."""
    env = BatchedSpeakerListener(episodes, seed=seed)
    Arena(env, OpponentSet(speaker_listener_opponents()), None, seed).reset(seed)
    return env.get_state()


def listener_bounds(
    episodes: int,
    seed: int,
    integration: str = 'mpe2',
    cost: str = 'squared',
    beam: int = DEFAULT_BEAM,
) -> ListenerBounds:
    """Ceilings on the listener's return over ``episodes`` initial states of the environment.

    The initial states are :func:`speaker_listener_starts` (the cost does not change them).
    """
    state = speaker_listener_starts(episodes, seed)
    start = state.agent_position[:, _LISTENER]
    landmarks = state.landmark_position
    goal = state.goal[:, _LISTENER]
    rows = np.arange(episodes)
    at_rest = np.zeros_like(start)
    informed = best_plans(start - landmarks[rows, goal], at_rest, HORIZON, integration, cost, beam)
    # Blind first move m, then the best plan towards each landmark g: value[m, g] per episode.
    moves, goals = len(MOVEMENTS), landmarks.shape[1]
    value = np.zeros((moves, goals, episodes))
    for move in range(moves):
        position, speed = start.copy(), at_rest.copy()
        integrate(position, speed, np.broadcast_to(movement_force(np.array(move)), speed.shape), integration)
        for target in range(goals):
            offset = position - landmarks[:, target]
            rest = best_plans(offset, speed, HORIZON - 1, integration, cost, beam)
            value[move, target] = rest.returns - goal_cost(offset, cost)
    first = value.mean(axis=1).argmax(axis=0)  # the best move on average over the goals
    return ListenerBounds(integration, cost, informed.returns, value[first, goal, rows])


def _interval(returns: NDArray[np.float64]) -> str:
    half = 1.96 * returns.std(ddof=1) / np.sqrt(len(returns)) if len(returns) > 1 else float('nan')
    return f'{returns.mean():.2f} +- {half:.2f}'


def format_bounds(bounds: list[ListenerBounds]) -> str:
    """A Markdown table: one row per integration order and cost, mean +- 95% CI over episodes."""
    lines = [
        '| integration | cost | goal known before the first move (FIOM) | goal known after it (LIOM) |',
        '|---|---|---:|---:|',
    ]
    for bound in bounds:
        lines.append(
            f'| {bound.integration} | {bound.cost} | {_interval(bound.informed)} '
            f'| {_interval(bound.after_first_move)} |'
        )
    return '\n'.join(lines)


def _run(arguments: argparse.Namespace) -> int:
    if arguments.episodes < 2:
        msg = f'--episodes must be at least 2 (a confidence interval needs two), got {arguments.episodes}'
        raise ValueError(msg)
    bounds = [
        listener_bounds(arguments.episodes, arguments.seed, integration, arguments.cost, arguments.beam)
        for integration in arguments.integration
    ]
    print(
        f'# speaker-listener, {arguments.episodes} initial states (seed {arguments.seed}), '
        f'{HORIZON} steps, beam {arguments.beam}'
    )
    print(format_bounds(bounds))
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom bound``."""
    parser = commands.add_parser(
        'bound',
        help="the best return speaker-listener's physics allows a listener that knows its goal",
        description=(
            'Search, per initial state of speaker-listener, the movement sequence with the best '
            'return, with the goal known before the first move (FIOM) or only after it (LIOM), '
            'under mpe2 physics (these environments) and the original multi-agent particle '
            "environments' (the paper's)."
        ),
    )
    parser.add_argument('--episodes', type=int, default=10_000, help='initial states (default 10000)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the initial states (default 0)')
    parser.add_argument(
        '--integration',
        nargs='+',
        choices=INTEGRATIONS,
        default=list(INTEGRATIONS),
        help='physics step orders to bound (default: both)',
    )
    parser.add_argument('--cost', choices=GOAL_COSTS, default='squared', help='goal cost (default squared)')
    parser.add_argument(
        '--beam', type=int, default=DEFAULT_BEAM, help=f'sequences kept per step (default {DEFAULT_BEAM})'
    )
    parser.set_defaults(run=_run)
