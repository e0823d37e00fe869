"""Lockstep stepping of an arena from keyed actions: the env node's logic, without ROS.

The env node publishes one *tick* for all copies: each copy's observation at step t of its
current episode, keyed by (copy, episode, step). It steps the arena once every copy has been
answered with an action for exactly that key. Answers for other keys (an old tick, a future step,
an unknown copy, a second answer) are refused with a reason and change nothing.

If the answers do not all arrive in time, :meth:`Lockstep.truncate` ends every copy's episode
without stepping (a timeout is a lost agent, not a lost copy) and starts new ones: the env node
never waits forever and the episode counter keeps counting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_env_node.arena import Arena
from liom_env_node.vector import BatchObservation

__all__ = ['Finals', 'Lockstep', 'Tick']


@dataclass(frozen=True)
class Finals:
    """The last observation of episodes that just ended (it expects no action)."""

    copy: NDArray[np.int64]
    episode: NDArray[np.int64]
    step: NDArray[np.int64]
    """Step index of the final observation (the episode's length)."""
    observation: NDArray[np.float32]
    reward: NDArray[np.float32]
    """Reward of the transition into the final observation (0 for a timeout)."""
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]


@dataclass(frozen=True)
class Tick:
    """What to publish after a reset, a step or a truncation, in this order."""

    finals: Finals | None
    """Episodes that ended since the previous tick."""
    acted: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None
    """The opponent's actions of the step just taken: (copy, episode, step, action (copies, components))."""
    started: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None
    """Copies that started an episode at this tick: (copy, episode, opponent id)."""
    episode: NDArray[np.int64]
    """Current episode of every copy."""
    step: NDArray[np.int64]
    """Current step of every copy."""
    observation: NDArray[np.float32]
    """o_1 of every copy at this tick."""
    reward: NDArray[np.float32]
    """r_1 of the transition into this observation (0 at an episode's first step)."""
    opponent_observation: NDArray[np.float32]
    """o_-1 of every copy at this tick."""


class Lockstep:
    """Steps ``arena`` tick by tick from actions keyed by (copy, episode, step)."""

    def __init__(self, arena: Arena, seed: int) -> None:
        self.arena = arena
        self.seed = seed
        copies = arena.copies
        self.copies = copies
        self.action_sizes = np.asarray(arena.env.spaces.controlled_action_sizes, dtype=np.int64)
        self._action = np.zeros((copies, self.action_sizes.size), dtype=np.int64)
        self._answered = np.zeros(copies, dtype=np.bool_)
        self._current: BatchObservation | None = None
        self._tick: Tick | None = None

    @property
    def tick(self) -> Tick:
        """The tick waiting for answers.

        Raises:
            RuntimeError: :meth:`reset` was not called.
        """
        if self._tick is None:
            msg = 'reset the lockstep arena first'
            raise RuntimeError(msg)
        return self._tick

    @property
    def complete(self) -> bool:
        """Every copy has answered the current tick."""
        return bool(self._answered.all())

    @property
    def answered(self) -> int:
        """Copies that answered the current tick."""
        return int(self._answered.sum())

    def reset(self) -> Tick:
        """Start every copy afresh (episode counters from 0)."""
        self._current = self.arena.reset(self.seed)
        everyone = np.arange(self.copies)
        return self._new_tick(None, None, everyone, np.zeros(self.copies, np.float32))

    def answer(
        self,
        copy: NDArray[np.int64],
        episode: NDArray[np.int64],
        step: NDArray[np.int64],
        action: NDArray[np.int64],
    ) -> dict[str, int]:
        """Accept the actions of rows whose key is the current tick's; return refused rows by reason.

        A refused row changes nothing. Reasons: ``unknown copy``, ``stale`` (an earlier episode
        or step), ``future`` (a later one), ``duplicate`` (that copy already answered),
        ``invalid action`` (outside the action space).
        """
        tick = self.tick
        copy = np.asarray(copy, dtype=np.int64)
        episode = np.asarray(episode, dtype=np.int64)
        step = np.asarray(step, dtype=np.int64)
        action = np.asarray(action, dtype=np.int64).reshape(copy.shape[0], -1)
        refused: dict[str, int] = {}

        def refuse(mask: NDArray[np.bool_], reason: str) -> None:
            if mask.any():
                refused[reason] = refused.get(reason, 0) + int(mask.sum())

        known = (copy >= 0) & (copy < self.copies)
        refuse(~known, 'unknown copy')
        index = np.where(known, copy, 0)
        expected_episode, expected_step = tick.episode[index], tick.step[index]
        later = (episode > expected_episode) | ((episode == expected_episode) & (step > expected_step))
        earlier = (episode < expected_episode) | ((episode == expected_episode) & (step < expected_step))
        refuse(known & earlier, 'stale')
        refuse(known & later, 'future')
        current = known & ~earlier & ~later
        if action.shape[1] != self.action_sizes.size:
            refuse(current, 'invalid action')
            return refused
        valid = ((action >= 0) & (action < self.action_sizes)).all(axis=1)
        refuse(current & ~valid, 'invalid action')
        current &= valid
        first_seen = np.zeros_like(current)
        rows = np.flatnonzero(current)
        _, first = np.unique(copy[rows], return_index=True)
        first_seen[rows[first]] = True
        duplicate = current & (~first_seen | self._answered[index])
        refuse(duplicate, 'duplicate')
        accept = current & ~duplicate
        self._action[copy[accept]] = action[accept]
        self._answered[copy[accept]] = True
        return refused

    def step(self) -> Tick:
        """Step every copy with its answer.

        Raises:
            RuntimeError: Some copy has not answered yet.
        """
        if not self.complete:
            msg = f'{self.copies - self.answered} of {self.copies} copies have not answered'
            raise RuntimeError(msg)
        tick = self.tick
        arena_step = self.arena.step(self._action.copy())
        result = arena_step.result
        self._current = BatchObservation(result.observation, result.opponent_observation)
        everyone = np.arange(self.copies)
        acted = (everyone, tick.episode.copy(), tick.step.copy(), arena_step.opponent_action)
        done = result.done
        finals = None
        if done.any():
            finals = Finals(
                copy=everyone[done],
                episode=tick.episode[done],
                step=tick.step[done] + 1,
                observation=result.final_observation[done],
                reward=result.reward[done],
                terminated=result.terminated[done],
                truncated=result.truncated[done],
            )
        reward = np.where(done, np.float32(0.0), result.reward).astype(np.float32)
        return self._new_tick(finals, acted, everyone[done], reward)

    def truncate(self) -> Tick:
        """End every copy's episode where it stands (a timeout) and start new ones."""
        tick = self.tick
        everyone = np.arange(self.copies)
        finals = Finals(
            copy=everyone,
            episode=tick.episode.copy(),
            step=tick.step.copy(),
            observation=tick.observation,
            reward=np.zeros(self.copies, np.float32),
            terminated=np.zeros(self.copies, np.bool_),
            truncated=np.ones(self.copies, np.bool_),
        )
        self._current = self.arena.reset_copies(np.ones(self.copies, dtype=np.bool_))
        return self._new_tick(finals, None, everyone, np.zeros(self.copies, np.float32))

    def _new_tick(
        self,
        finals: Finals | None,
        acted: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None,
        started: NDArray[np.int64],
        reward: NDArray[np.float32],
    ) -> Tick:
        assert self._current is not None
        episode = self.arena.episode.copy()
        self._answered[:] = False
        self._tick = Tick(
            finals=finals,
            acted=acted,
            started=(started, episode[started], self.arena.opponent_id[started].copy())
            if started.size
            else None,
            episode=episode,
            step=self.arena.env.episode_step,
            observation=self._current.observation,
            reward=reward,
            opponent_observation=self._current.opponent_observation,
        )
        return self._tick
