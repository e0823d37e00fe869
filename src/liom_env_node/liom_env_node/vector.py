"""The batched environment interface: N copies of a two-agent environment stepped as arrays.

A batched environment holds ``copies`` independent copies of one environment and steps them all
with one call. Copies reset themselves when their episode ends (the observation returned for such
a copy is the first one of its next episode; the last one of the finished episode is kept in
``final_observation``), and each step reports the finished episodes' returns and lengths.

Agent 1 is the controlled agent (the one LIOM learns for); agent -1 is the opponent. Both act
every step: the controlled agent's actions come from the learner, the opponent's from an
:class:`~liom_env_node.opponents.OpponentSet`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from liom_env_node.actions import check_actions

__all__ = [
    'BatchObservation',
    'BatchStep',
    'BatchedEnv',
    'CopyBatch',
    'EnvironmentSpaces',
]


class CopyBatch:
    """Mixin for a frozen dataclass whose fields are all arrays with a leading copy axis."""

    def select(self, rows: NDArray[np.int64] | NDArray[np.bool_] | slice | int) -> Self:
        """Return the state of the chosen copies (an int selects one copy, kept as a batch of one)."""
        index = [rows] if isinstance(rows, int) else rows
        values: dict[str, Any] = {f.name: np.array(getattr(self, f.name)[index]) for f in fields(self)}  # type: ignore[arg-type]
        return type(self)(**values)

    @classmethod
    def concatenate(cls, states: Sequence[Self]) -> Self:
        """Stack the copies of several states into one batch."""
        values: dict[str, Any] = {
            f.name: np.concatenate([getattr(state, f.name) for state in states])
            for f in fields(cls)  # type: ignore[arg-type]
        }
        return cls(**values)


@dataclass(frozen=True)
class EnvironmentSpaces:
    """Shapes of what the two agents observe and do."""

    controlled_observation_dim: int
    """Length of the controlled agent's observation o_1."""
    opponent_observation_dim: int
    """Length of the opponent's observation o_-1."""
    controlled_action_sizes: tuple[int, ...]
    """Component sizes of the controlled agent's discrete action a_1."""
    opponent_action_sizes: tuple[int, ...]
    """Component sizes of the opponent's discrete action a_-1."""


@dataclass(frozen=True)
class BatchObservation:
    """What both agents observe, one row per copy."""

    observation: NDArray[np.float32]
    """Controlled agent's observations o_1, shape (copies, controlled_observation_dim)."""
    opponent_observation: NDArray[np.float32]
    """Opponent's observations o_-1, shape (copies, opponent_observation_dim)."""


@dataclass(frozen=True)
class BatchStep:
    """Result of stepping every copy once."""

    observation: NDArray[np.float32]
    """o_1 after the step; for a copy whose episode ended, the first o_1 of its next episode."""
    opponent_observation: NDArray[np.float32]
    """o_-1 after the step, auto-reset like ``observation``."""
    reward: NDArray[np.float32]
    """r_1 of this step, shape (copies,)."""
    opponent_reward: NDArray[np.float32]
    """r_-1 of this step, shape (copies,)."""
    terminated: NDArray[np.bool_]
    """The episode reached a terminal state."""
    truncated: NDArray[np.bool_]
    """The episode hit the time limit (or was cut) without a terminal state."""
    final_observation: NDArray[np.float32]
    """o_1 the step produced, before any auto-reset (the last observation of a finished episode)."""
    final_opponent_observation: NDArray[np.float32]
    """o_-1 the step produced, before any auto-reset."""
    episode_return: NDArray[np.float64]
    """Controlled agent's return of the episode that ended here; 0 where none ended."""
    opponent_episode_return: NDArray[np.float64]
    """Opponent's return of the episode that ended here; 0 where none ended."""
    episode_length: NDArray[np.int64]
    """Length of the episode that ended here; 0 where none ended."""

    @property
    def done(self) -> NDArray[np.bool_]:
        """Copies whose episode ended at this step."""
        return self.terminated | self.truncated


class BatchedEnv(ABC):
    """Base of the batched environments: action checks, auto-reset and episode bookkeeping.

    Subclasses implement the simulation in :meth:`_reset_copies`, :meth:`_advance` and
    :meth:`_observe`. The built-in batched environments also expose their full state
    (``get_state`` / ``set_state``) so that tests can load the state of a reference environment.
    """

    controlled_agent: str = 'controlled'
    opponent_agent: str = 'opponent'

    def __init__(self, copies: int, spaces: EnvironmentSpaces, seed: int | None = None) -> None:
        if copies < 1:
            msg = f'copies must be at least 1, got {copies}'
            raise ValueError(msg)
        self.copies = copies
        self.spaces = spaces
        self.rng = np.random.default_rng(seed)
        self._return = np.zeros(copies)
        self._opponent_return = np.zeros(copies)
        self._length = np.zeros(copies, dtype=np.int64)

    @property
    def episode_step(self) -> NDArray[np.int64]:
        """Step t of each copy's running episode (0 right after its reset)."""
        return self._length.copy()

    def reset(self, seed: int | None = None) -> BatchObservation:
        """Start a new episode in every copy; ``seed`` re-seeds the environment's generator."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        return self.reset_copies(np.ones(self.copies, dtype=np.bool_))

    def reset_copies(self, mask: NDArray[np.bool_]) -> BatchObservation:
        """Start a new episode in the copies selected by ``mask``; the others keep going."""
        mask = np.asarray(mask, dtype=np.bool_)
        if mask.shape != (self.copies,):
            msg = f'reset mask of shape {mask.shape} does not match {self.copies} copies'
            raise ValueError(msg)
        self._reset_copies(mask)
        self._return[mask] = 0.0
        self._opponent_return[mask] = 0.0
        self._length[mask] = 0
        observation, opponent_observation = self._observe()
        return BatchObservation(observation, opponent_observation)

    def step(self, action: object, opponent_action: object) -> BatchStep:
        """Step every copy with the two agents' actions, each of shape (copies, components).

        Raises:
            ValueError: An action has the wrong shape or lies outside its agent's action space.
        """
        controlled = check_actions(
            self.controlled_agent, action, self.spaces.controlled_action_sizes, self.copies
        )
        opponent = check_actions(
            self.opponent_agent, opponent_action, self.spaces.opponent_action_sizes, self.copies
        )
        reward, opponent_reward, terminated, truncated = self._advance(controlled, opponent)
        self._return += reward
        self._opponent_return += opponent_reward
        self._length += 1
        final_observation, final_opponent_observation = self._observe()
        done = terminated | truncated
        episode_return = np.where(done, self._return, 0.0)
        opponent_episode_return = np.where(done, self._opponent_return, 0.0)
        episode_length = np.where(done, self._length, 0)
        if done.any():
            restarted = self.reset_copies(done)
            observation, opponent_observation = restarted.observation, restarted.opponent_observation
        else:
            observation, opponent_observation = final_observation, final_opponent_observation
        return BatchStep(
            observation=observation,
            opponent_observation=opponent_observation,
            reward=reward.astype(np.float32),
            opponent_reward=opponent_reward.astype(np.float32),
            terminated=terminated,
            truncated=truncated,
            final_observation=final_observation,
            final_opponent_observation=final_opponent_observation,
            episode_return=episode_return,
            opponent_episode_return=opponent_episode_return,
            episode_length=episode_length,
        )

    def _restart_statistics(self) -> None:
        """Zero the running episode returns and lengths (after loading a state)."""
        self._return[:] = 0.0
        self._opponent_return[:] = 0.0
        self._length[:] = 0

    @abstractmethod
    def _reset_copies(self, mask: NDArray[np.bool_]) -> None:
        """Draw fresh initial states for the selected copies from ``self.rng``."""

    @abstractmethod
    def _advance(
        self, action: NDArray[np.int64], opponent_action: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """Apply one joint action; return (reward, opponent_reward, terminated, truncated)."""

    @abstractmethod
    def _observe(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Return the current (controlled, opponent) observations as fresh arrays."""
