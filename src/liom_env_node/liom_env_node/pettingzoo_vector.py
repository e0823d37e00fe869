"""Any two-agent PettingZoo ``ParallelEnv``, N copies of it behind the batched interface.

This is the path for environments without a batched implementation (and the yardstick the batched
ones are measured against): each copy is a separate ``ParallelEnv`` stepped in a Python loop.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from liom_env_node.environments import EnvironmentSpec
from liom_env_node.vector import BatchedEnv

__all__ = ['PettingZooVectorEnv', 'make_vector_env']

_SEED_RANGE = 2**31


class PettingZooVectorEnv(BatchedEnv):
    """N reference environments of one spec, reset and stepped one after the other.

    Each reset of a copy draws that copy's seed from the vector's generator, so a seeded vector is
    reproducible. An episode ends for both agents when either is terminated or truncated.
    """

    def __init__(self, spec: EnvironmentSpec, copies: int, seed: int | None = None) -> None:
        super().__init__(copies, spec.spaces(), seed)
        self.controlled_agent = spec.controlled_agent
        self.opponent_agent = spec.opponent_agent
        self._envs: list[ParallelEnv[str, Any, Any]] = [spec.make_reference() for _ in range(copies)]
        self._observation = np.zeros((copies, self.spaces.controlled_observation_dim), dtype=np.float32)
        self._opponent_observation = np.zeros(
            (copies, self.spaces.opponent_observation_dim), dtype=np.float32
        )
        self._single_controlled = len(self.spaces.controlled_action_sizes) == 1
        self._single_opponent = len(self.spaces.opponent_action_sizes) == 1

    def close(self) -> None:
        """Close every copy."""
        for env in self._envs:
            env.close()  # type: ignore[no-untyped-call]  # PettingZoo leaves close() unannotated

    def _reset_copies(self, mask: NDArray[np.bool_]) -> None:
        for i in np.flatnonzero(mask):
            observations, _ = self._envs[i].reset(seed=int(self.rng.integers(_SEED_RANGE)))
            self._store(int(i), observations)

    def _advance(
        self, action: NDArray[np.int64], opponent_action: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        reward = np.zeros(self.copies)
        opponent_reward = np.zeros(self.copies)
        terminated = np.zeros(self.copies, dtype=np.bool_)
        truncated = np.zeros(self.copies, dtype=np.bool_)
        controlled, opponent = self.controlled_agent, self.opponent_agent
        for i, env in enumerate(self._envs):
            actions = {
                controlled: int(action[i, 0]) if self._single_controlled else action[i],
                opponent: int(opponent_action[i, 0]) if self._single_opponent else opponent_action[i],
            }
            observations, rewards, terminations, truncations, _ = env.step(actions)
            reward[i] = rewards[controlled]
            opponent_reward[i] = rewards[opponent]
            terminated[i] = terminations[controlled] or terminations[opponent]
            truncated[i] = not terminated[i] and (truncations[controlled] or truncations[opponent])
            self._store(i, observations)
        return reward, opponent_reward, terminated, truncated

    def _store(self, copy: int, observations: dict[str, NDArray[np.float32]]) -> None:
        self._observation[copy] = observations[self.controlled_agent]
        self._opponent_observation[copy] = observations[self.opponent_agent]

    def _observe(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        return self._observation.copy(), self._opponent_observation.copy()


def make_vector_env(
    spec: EnvironmentSpec, copies: int, seed: int | None = None, batched: bool = True
) -> BatchedEnv:
    """Build ``copies`` copies of an environment: batched when it has a batched implementation.

    Args:
        spec: The environment.
        copies: Number of copies.
        seed: Seed of the environment's generator.
        batched: Use the batched implementation if there is one; ``False`` forces the PettingZoo path.
    """
    if batched and spec.make_batched is not None:
        return spec.make_batched(copies, seed)
    return PettingZooVectorEnv(spec, copies, seed)
