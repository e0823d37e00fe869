"""The messages the env and agent nodes would publish for an in-process rollout (for join and bag tests)."""

from __future__ import annotations

from typing import Any

import numpy as np

from liom_msgs_py import (
    AgentActionBatch,
    AgentObservationBatch,
    OpponentActionBatch,
    OpponentObservationBatch,
    StepKeys,
)
from liom_trainer.rollout import ArenaActor

ARENA = '/arena_0'


def keys(copy, episode, step) -> StepKeys:
    return StepKeys(
        copy=np.asarray(copy, np.uint32),
        episode=np.asarray(episode, np.uint64),
        step=np.asarray(step, np.uint32),
    )


class Recorder:
    """Turns every in-process acting step into the messages the env and agent nodes would publish."""

    def __init__(self, actor: ArenaActor) -> None:
        self.actor = actor
        self.messages: list[Any] = []
        self.reward = np.zeros(actor.copies, np.float32)
        step = actor.step
        actor.step = self.step  # type: ignore[method-assign]
        self._step = step

    def step(self, trace: bool = False):
        """Record the tick, act, record the answers and any final observations."""
        actor = self.actor
        copies = np.arange(actor.copies)
        episode = actor.arena.episode.copy()
        t = actor.arena.env.episode_step
        reward = np.where(t == 0, np.float32(0.0), self.reward)
        no = np.zeros(actor.copies, np.bool_)
        tick = keys(copies, episode, t)
        self.messages.append(AgentObservationBatch(ARENA, tick, actor.observation.copy(), reward, no, no))
        acted = self._step(trace)
        result = acted.arena.result
        self.messages.append(
            OpponentObservationBatch(ARENA, tick, acted.opponent_observation.astype(np.float32))
        )
        self.messages.append(AgentActionBatch(ARENA, tick, acted.action.astype(np.int32)))
        self.messages.append(OpponentActionBatch(ARENA, tick, acted.arena.opponent_action.astype(np.int32)))
        done = result.done
        if done.any():
            self.messages.append(
                AgentObservationBatch(
                    ARENA,
                    keys(copies[done], episode[done], t[done] + 1),
                    result.final_observation[done],
                    result.reward[done],
                    result.terminated[done],
                    result.truncated[done],
                )
            )
        self.reward = result.reward.copy()
        return acted
