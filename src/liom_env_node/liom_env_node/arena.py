"""An arena: copies of an environment in which members of an opponent set play the opponent.

Every copy plays one opponent per episode, drawn uniformly from the selected member ids at the
start of the episode (the paper's protocol); the opponent acts on its own observation, with its
own recurrent state reset at each episode start. The caller supplies the controlled agent's
actions. This is what the trainers and the env node step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_env_node.opponents import OpponentSet
from liom_env_node.vector import BatchedEnv, BatchObservation, BatchStep

__all__ = ['Arena', 'ArenaStep']


@dataclass(frozen=True)
class ArenaStep:
    """One step of every copy, with what the opponent did."""

    result: BatchStep
    """The environment's step result (auto-reset, episode statistics)."""
    opponent_action: NDArray[np.int64]
    """a_-1 the opponents chose for this step, shape (copies, components)."""
    opponent_id: NDArray[np.int64]
    """Member that played the episode this step belongs to, shape (copies,)."""
    episode: NDArray[np.int64]
    """Episode counter of that episode per copy."""


class Arena:
    """A batched environment plus an opponent set, stepped with the controlled agent's actions."""

    def __init__(
        self,
        env: BatchedEnv,
        opponents: OpponentSet,
        opponent_ids: Sequence[int] | None = None,
        seed: int | None = None,
    ) -> None:
        self.env = env
        self.opponents = opponents
        self.opponent_ids = np.asarray(
            opponents.check_ids(opponents.ids if opponent_ids is None else opponent_ids),
            dtype=np.int64,
        )
        self.rng = np.random.default_rng(seed)
        copies = env.copies
        self.opponent_id = np.zeros(copies, dtype=np.int64)
        self.episode = np.zeros(copies, dtype=np.int64)
        self._opponent_state = opponents.initial_state(copies)
        self._current: BatchObservation | None = None

    @property
    def copies(self) -> int:
        """Number of environment copies."""
        return self.env.copies

    def reset(self, seed: int | None = None) -> BatchObservation:
        """Start every copy afresh with new opponents; ``seed`` re-seeds environment and opponents."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._current = self.env.reset(None if seed is None else int(self.rng.integers(2**31)))
        self.episode[:] = 0
        self._draw_opponents(np.ones(self.copies, dtype=np.bool_))
        return self._current

    def reset_copies(self, mask: NDArray[np.bool_]) -> BatchObservation:
        """End the current episode of the selected copies early and start their next one."""
        self._current = self.env.reset_copies(mask)
        self.episode[mask] += 1
        self._draw_opponents(mask)
        return self._current

    def step(self, action: object) -> ArenaStep:
        """Let the opponents act, then step every copy with (action, opponent action).

        Raises:
            RuntimeError: :meth:`reset` was not called first.
            ValueError: ``action`` has the wrong shape or lies outside the controlled agent's space.
        """
        if self._current is None:
            msg = 'reset the arena before stepping it'
            raise RuntimeError(msg)
        opponent_action, self._opponent_state = self.opponents.act(
            self.opponent_id, self._current.opponent_observation, self._opponent_state, self.rng
        )
        result = self.env.step(action, opponent_action)
        step = ArenaStep(result, opponent_action, self.opponent_id.copy(), self.episode.copy())
        self._current = BatchObservation(result.observation, result.opponent_observation)
        done = result.done
        if done.any():
            self.episode[done] += 1
            self._draw_opponents(done)
        return step

    def _draw_opponents(self, mask: NDArray[np.bool_]) -> None:
        count = int(mask.sum())
        self.opponent_id[mask] = self.rng.choice(self.opponent_ids, size=count)
        self._opponent_state[mask] = 0.0
