"""Batched point-mass physics of the multi-agent particle environments (mpe2 1.2.0's rules).

mpe2 moves each agent as a unit point mass: a discrete movement picks an acceleration of
``SENSITIVITY`` along one axis, and every step integrates position with the old velocity, damps
the velocity, then adds the acceleration. Nothing in speaker-listener or double
speaker-listener collides. These functions apply exactly that, for every copy at once, in
float64 like mpe2, so that the batched environments reproduce mpe2 to rounding.

The original multi-agent particle environments (``multiagent``, which the paper's authors ran)
order a step the other way round: damp, accelerate, then move with the new velocity, so an
action moves the agent in the step it is taken. :func:`integrate` applies either
(:data:`INTEGRATIONS`); the environments use mpe2's, their ``*_mpe`` variants the original's.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_env_node.vector import CopyBatch

__all__ = [
    'DAMPING',
    'DT',
    'GOAL_COSTS',
    'HORIZON',
    'INTEGRATIONS',
    'LANDMARK_RGBA',
    'MESSAGE_SIZE',
    'MOVEMENTS',
    'SENSITIVITY',
    'ParticleState',
    'check_goal_cost',
    'check_integration',
    'goal_cost',
    'integrate',
    'movement_force',
    'one_hot',
]

DT = 0.1
"""Simulation time step of mpe2's World."""
LANDMARK_RGBA: tuple[tuple[float, float, float, float], ...] = (
    (0.65, 0.15, 0.15, 1.0),
    (0.15, 0.65, 0.15, 1.0),
    (0.15, 0.15, 0.65, 1.0),
)
"""mpe2's colours of the three landmarks (red, green, blue), in the observations' order."""
DAMPING = 0.25
"""Fraction of velocity lost per step."""
SENSITIVITY = 5.0
"""Acceleration of a discrete movement (mpe2's default when an agent sets no ``accel``)."""
HORIZON = 25
"""Episode length of both particle environments (the paper's and mpe2's ``max_cycles``)."""
MESSAGE_SIZE = 5
"""Length of the one-hot communication message, as in the paper (mpe2 uses 3 and 10)."""
MOVEMENTS = np.array([[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
"""Unit direction of each movement action: no-op, left (-x), right (+x), down (-y), up (+y)."""
GOAL_COSTS = ('squared', 'euclidean')
"""How an agent's distance to its goal becomes the reward's cost: its square (mpe2's and the
authors' code, the default) or the distance itself (the paper's text, §5.1)."""
INTEGRATIONS = ('mpe2', 'mpe')
"""Order of a physics step: ``mpe2`` moves with the old velocity, then damps and accelerates;
``mpe`` (the original ``multiagent`` package) damps and accelerates, then moves with the new one.
The environments' ``*_mpe`` variants use the latter."""


def _one_of(value: str, allowed: tuple[str, ...], what: str) -> str:
    if value not in allowed:
        msg = f'unknown {what} {value!r}: use one of {", ".join(allowed)}'
        raise ValueError(msg)
    return value


def check_goal_cost(cost: str) -> str:
    """Return ``cost`` if it is one of :data:`GOAL_COSTS`.

    Raises:
        ValueError: It is not.
    """
    return _one_of(cost, GOAL_COSTS, 'goal cost')


def goal_cost(delta: NDArray[np.float64], cost: str) -> NDArray[np.float64]:
    """Squared or Euclidean length of goal offsets along the last axis (``cost``: see :data:`GOAL_COSTS`)."""
    squared: NDArray[np.float64] = np.sum(np.square(delta), axis=-1)
    return squared if cost == 'squared' else np.sqrt(squared)


@dataclass(frozen=True)
class ParticleState(CopyBatch):
    """Full state of a batch of particle-environment copies (leading axis: copy)."""

    agent_position: NDArray[np.float64]
    """Positions, shape (copies, agents, 2), agents in the environment's ``possible_agents`` order."""
    agent_velocity: NDArray[np.float64]
    """Velocities, shape (copies, agents, 2)."""
    landmark_position: NDArray[np.float64]
    """Positions of the red, green and blue landmarks, shape (copies, 3, 2)."""
    message: NDArray[np.float64]
    """Message each agent sent last step (one-hot, zeros before the first), shape (copies, agents, 5)."""
    goal: NDArray[np.int64]
    """Landmark each agent must reach, shape (copies, agents); a speaker holds its listener's goal."""
    step: NDArray[np.int64]
    """Steps taken in the current episode, shape (copies,)."""

    @property
    def copies(self) -> int:
        """Number of copies in the batch."""
        return int(self.step.shape[0])


def movement_force(movement: NDArray[np.int64]) -> NDArray[np.float64]:
    """Return the force of each movement action (any shape), with a trailing axis of 2."""
    return MOVEMENTS[movement] * SENSITIVITY


def check_integration(order: str) -> str:
    """Return ``order`` if it is one of :data:`INTEGRATIONS`.

    Raises:
        ValueError: It is not.
    """
    return _one_of(order, INTEGRATIONS, 'integration order')


def integrate(
    position: NDArray[np.float64],
    velocity: NDArray[np.float64],
    force: NDArray[np.float64],
    order: str = 'mpe2',
) -> None:
    """Advance positions and velocities in place by one step, in ``order`` (see :data:`INTEGRATIONS`).

    Raises:
        ValueError: ``order`` is not one of :data:`INTEGRATIONS`.
    """
    if check_integration(order) == 'mpe2':
        position += velocity * DT
    velocity *= 1 - DAMPING
    # Both packages divide by the unit mass before scaling by dt; keep the order so rounding matches.
    velocity += (force / 1.0) * DT
    if order == 'mpe':
        position += velocity * DT


def one_hot(index: NDArray[np.int64], size: int) -> NDArray[np.float64]:
    """Return one-hot rows for integer indices of any shape."""
    return _identity(size)[index]


@functools.cache
def _identity(size: int) -> NDArray[np.float64]:
    # Built once per size: np.eye costs more than the indexing on a 10-copy batch.
    identity = np.eye(size)
    identity.setflags(write=False)
    return identity
