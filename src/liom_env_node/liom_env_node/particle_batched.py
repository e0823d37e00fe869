"""Shared state handling of the batched particle environments."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from liom_env_node.particles import (
    HORIZON,
    MESSAGE_SIZE,
    ParticleState,
    check_goal_cost,
    check_integration,
    goal_cost,
)
from liom_env_node.vector import BatchedEnv, EnvironmentSpaces

__all__ = ['BatchedParticleEnv']

LANDMARKS = 3


class BatchedParticleEnv(BatchedEnv):
    """Holds every copy's positions, velocities, messages and goals as arrays, float64 like mpe2.

    Initial states follow mpe2's ``reset_world``: goals uniform over the three landmarks, agents and
    landmarks uniform in [-1, 1]^2, velocities and messages zero. ``integration`` is the physics
    step's order (:data:`~liom_env_node.particles.INTEGRATIONS`).
    """

    def __init__(
        self,
        copies: int,
        spaces: EnvironmentSpaces,
        seed: int | None = None,
        cost: str = 'squared',
        integration: str = 'mpe2',
    ) -> None:
        super().__init__(copies, spaces, seed)
        self._cost = check_goal_cost(cost)
        self._integration = check_integration(integration)
        agents = 2
        self._position = np.zeros((copies, agents, 2))
        self._velocity = np.zeros((copies, agents, 2))
        self._landmark = np.zeros((copies, LANDMARKS, 2))
        self._message = np.zeros((copies, agents, MESSAGE_SIZE))
        self._goal = np.zeros((copies, agents), dtype=np.int64)
        self._step = np.zeros(copies, dtype=np.int64)
        self._horizon = HORIZON
        self._rows = np.arange(copies)

    def get_state(self) -> ParticleState:
        """Return a copy of every copy's state."""
        return ParticleState(
            agent_position=self._position.copy(),
            agent_velocity=self._velocity.copy(),
            landmark_position=self._landmark.copy(),
            message=self._message.copy(),
            goal=self._goal.copy(),
            step=self._step.copy(),
        )

    def set_state(self, state: ParticleState) -> None:
        """Load every copy's state.

        Raises:
            ValueError: The state's shapes do not match this batch.
        """
        for name, target, value in (
            ('agent_position', self._position, state.agent_position),
            ('agent_velocity', self._velocity, state.agent_velocity),
            ('landmark_position', self._landmark, state.landmark_position),
            ('message', self._message, state.message),
            ('goal', self._goal, state.goal),
            ('step', self._step, state.step),
        ):
            if value.shape != target.shape:
                msg = f'state field {name} has shape {value.shape}, this batch needs {target.shape}'
                raise ValueError(msg)
            target[...] = value
        self._restart_statistics()

    def _reset_copies(self, mask: NDArray[np.bool_]) -> None:
        count = int(mask.sum())
        goal = self.rng.integers(LANDMARKS, size=count)
        self._goal[mask] = self._goals_from(goal)
        self._position[mask] = self.rng.uniform(-1.0, 1.0, size=(count, 2, 2))
        self._landmark[mask] = self.rng.uniform(-1.0, 1.0, size=(count, LANDMARKS, 2))
        self._velocity[mask] = 0.0
        self._message[mask] = 0.0
        self._step[mask] = 0

    def _goals_from(self, draw: NDArray[np.int64]) -> NDArray[np.int64]:
        """Turn one goal draw per copy into the (copies, agents) goal table; subclasses may draw more."""
        return np.stack([draw, draw], axis=1)

    def _goal_cost(self, agent: int) -> NDArray[np.float64]:
        """Squared or Euclidean distance (the batch's goal cost) of ``agent`` to its goal, per copy."""
        goal = self._landmark[self._rows, self._goal[:, agent]]
        return goal_cost(self._position[:, agent] - goal, self._cost)

    def _goal_costs(self) -> NDArray[np.float64]:
        """The goal cost of every agent, (copies, agents)."""
        goal = self._landmark[self._rows[:, None], self._goal]
        return goal_cost(self._position - goal, self._cost)

    def _time_limit(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Return (terminated, truncated): these episodes only end at the horizon."""
        return np.zeros(self.copies, dtype=np.bool_), self._step >= self._horizon
