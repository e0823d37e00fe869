"""What the LIOM encoder reads at each step: the controlled agent's local information only.

The per-step input is [o1,t, onehot(a1,t-1), r1,t-1] (paper §4); the encoder-input ablations of
§5.5 drop one of the three. At an episode's first step the previous action and reward are zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['LocalInputs']


@dataclass(frozen=True)
class LocalInputs:
    """Which parts of the controlled agent's local history the encoder reads."""

    observation: bool = True
    """o1,t, the agent's own current observation."""
    action: bool = True
    """onehot(a1,t-1), the agent's own previous action."""
    reward: bool = True
    """r1,t-1, the agent's own previous reward."""

    def __post_init__(self) -> None:
        if not (self.observation or self.action or self.reward):
            msg = 'the encoder must read at least one of observation, action and reward'
            raise ValueError(msg)

    def dim(self, observation_dim: int, action_sizes: tuple[int, ...]) -> int:
        """Width of the per-step encoder input."""
        return observation_dim * self.observation + sum(action_sizes) * self.action + int(self.reward)

    def build(
        self,
        observation: NDArray[np.float32],
        previous_action: NDArray[np.float32],
        previous_reward: NDArray[np.float32],
    ) -> NDArray[np.float32]:
        """Concatenate the selected parts along the last axis (any leading shape).

        Args:
            observation: o1,t, (..., observation_dim).
            previous_action: one-hot a1,t-1, (..., sum(action_sizes)); zeros at episode starts.
            previous_reward: r1,t-1, (...); zero at episode starts.
        """
        parts = []
        if self.observation:
            parts.append(observation)
        if self.action:
            parts.append(previous_action)
        if self.reward:
            parts.append(previous_reward[..., None])
        built: NDArray[np.float32] = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=-1)
        return built
