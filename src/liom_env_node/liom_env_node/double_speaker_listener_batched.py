"""Double speaker-listener, batched: every copy stepped with array operations (independent of mpe2).

Same rules, observation layout and agents as :mod:`liom_env_node.double_speaker_listener`; the
controlled agent is ``agent_0`` (index 0 in the state), the opponent ``agent_1`` (index 1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from liom_env_node.particle_batched import LANDMARKS, BatchedParticleEnv
from liom_env_node.particles import MESSAGE_SIZE, MOVEMENTS, integrate, movement_force, one_hot
from liom_env_node.vector import EnvironmentSpaces

__all__ = ['DOUBLE_SPEAKER_LISTENER_SPACES', 'BatchedDoubleSpeakerListener']

DOUBLE_SPEAKER_LISTENER_SPACES = EnvironmentSpaces(
    controlled_observation_dim=2 + 2 * LANDMARKS + 2 + LANDMARKS + MESSAGE_SIZE,
    opponent_observation_dim=2 + 2 * LANDMARKS + LANDMARKS + MESSAGE_SIZE,
    controlled_action_sizes=(len(MOVEMENTS), MESSAGE_SIZE),
    opponent_action_sizes=(len(MOVEMENTS), MESSAGE_SIZE),
)
"""agent_0: 18-dim observation, agent_1: 16; both act with (movement 5, message 5)."""

_CONTROLLED, _OPPONENT = 0, 1


class BatchedDoubleSpeakerListener(BatchedParticleEnv):
    """N copies of double speaker-listener; the controlled agent is ``agent_0``."""

    controlled_agent = 'agent_0'
    opponent_agent = 'agent_1'

    def __init__(
        self, copies: int, seed: int | None = None, cost: str = 'squared', integration: str = 'mpe2'
    ) -> None:
        super().__init__(copies, DOUBLE_SPEAKER_LISTENER_SPACES, seed, cost, integration)
        self._joint = np.zeros((copies, 2, 2), np.int64)
        """(copies, agent, movement / message) joint action of the current step."""

    def _goals_from(self, draw: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.stack([draw, self.rng.integers(LANDMARKS, size=draw.shape[0])], axis=1)

    def _advance(
        self, action: NDArray[np.int64], opponent_action: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        joint = self._joint
        joint[:, _CONTROLLED] = action
        joint[:, _OPPONENT] = opponent_action
        integrate(self._position, self._velocity, movement_force(joint[:, :, 0]), self._integration)
        self._message[...] = one_hot(joint[:, :, 1], MESSAGE_SIZE)
        self._step += 1
        reward = -self._goal_costs().mean(axis=1)
        terminated, truncated = self._time_limit()
        return reward, reward, terminated, truncated

    def _observe(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        copies = self.copies
        views = []
        for me, other in ((_CONTROLLED, _OPPONENT), (_OPPONENT, _CONTROLLED)):
            position = self._position[:, me]
            parts = [self._velocity[:, me], (self._landmark - position[:, None]).reshape(copies, -1)]
            if me == _CONTROLLED:
                parts.append(self._position[:, other] - position)
            # Each agent sees the colour of the goal the other agent must reach.
            parts += [one_hot(self._goal[:, other], LANDMARKS), self._message[:, other]]
            views.append(np.concatenate(parts, axis=1).astype(np.float32))
        return views[0], views[1]
