"""Speaker-listener, batched: every copy stepped with array operations (independent of mpe2).

Same rules, observation layout and agents as :mod:`liom_env_node.speaker_listener`; the controlled
agent is the listener (index 1 in the state), the opponent the speaker (index 0).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from liom_env_node.particle_batched import LANDMARKS, BatchedParticleEnv
from liom_env_node.particles import MESSAGE_SIZE, MOVEMENTS, integrate, movement_force, one_hot
from liom_env_node.vector import EnvironmentSpaces

__all__ = ['SPEAKER_LISTENER_SPACES', 'BatchedSpeakerListener']

SPEAKER_LISTENER_SPACES = EnvironmentSpaces(
    controlled_observation_dim=2 + 2 * LANDMARKS + MESSAGE_SIZE,
    opponent_observation_dim=LANDMARKS,
    controlled_action_sizes=(len(MOVEMENTS),),
    opponent_action_sizes=(MESSAGE_SIZE,),
)
"""Listener: 13-dim observation, 5 movements; speaker: one-hot colour, 5 messages."""

_SPEAKER, _LISTENER = 0, 1


class BatchedSpeakerListener(BatchedParticleEnv):
    """N copies of speaker-listener; the controlled agent is the listener."""

    controlled_agent = 'listener_0'
    opponent_agent = 'speaker_0'

    def __init__(
        self, copies: int, seed: int | None = None, cost: str = 'squared', integration: str = 'mpe2'
    ) -> None:
        super().__init__(copies, SPEAKER_LISTENER_SPACES, seed, cost, integration)

    def _advance(
        self, action: NDArray[np.int64], opponent_action: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        # The speaker cannot move, so only the listener's point mass is integrated.
        integrate(
            self._position[:, _LISTENER],
            self._velocity[:, _LISTENER],
            movement_force(action[:, 0]),
            self._integration,
        )
        self._message[:, _SPEAKER] = one_hot(opponent_action[:, 0], MESSAGE_SIZE)
        self._step += 1
        reward = -self._goal_cost(_LISTENER)
        terminated, truncated = self._time_limit()
        return reward, reward, terminated, truncated

    def _observe(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        offsets = self._landmark - self._position[:, _LISTENER, None]
        listener = np.concatenate(
            [self._velocity[:, _LISTENER], offsets.reshape(self.copies, -1), self._message[:, _SPEAKER]],
            axis=1,
        )
        speaker = one_hot(self._goal[:, _LISTENER], LANDMARKS)
        return listener.astype(np.float32), speaker.astype(np.float32)
