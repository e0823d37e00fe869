"""The paper's evaluation protocol (§5.2).

Episodes against opponents drawn uniformly from the set, the embedding mean fed to the policy,
actions sampled from the stochastic policy, no learning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel
from liom_env_node.arena import Arena
from liom_trainer.methods import Method
from liom_trainer.rollout import ArenaActor
from liom_trainer.statistics import confidence_interval

__all__ = ['Evaluation', 'evaluate']


@dataclass(frozen=True)
class Evaluation:
    """Returns of one evaluation, one entry per episode."""

    returns: NDArray[np.float64]
    opponent_ids: NDArray[np.int64]
    opponent_returns: NDArray[np.float64]
    """The opponent's own return in the same episodes (the paper's Table 1 reports it)."""

    @property
    def mean(self) -> float:
        """Mean episodic return."""
        return float(self.returns.mean())

    @property
    def ci95(self) -> float:
        """Half-width of its 95% confidence interval."""
        return float(confidence_interval(self.returns))


def evaluate(arena: Arena, model: AgentModel, method: Method, seed: int) -> Evaluation:
    """Play one episode in every copy of ``arena`` (so ``arena.copies`` episodes) and report them.

    The arena is reset with ``seed`` (environments, opponent draws and action sampling), so the
    same weights and seed give the same evaluation.
    """
    actor = ArenaActor(arena, model, method)
    actor.reset(seed)
    copies = arena.copies
    returns = np.zeros(copies)
    opponent_ids = np.zeros(copies, np.int64)
    opponent_returns = np.zeros(copies)
    finished = np.zeros(copies, np.bool_)
    while not finished.all():
        acted = actor.step()
        result = acted.arena.result
        first = result.done & ~finished
        returns[first] = result.episode_return[first]
        opponent_ids[first] = acted.arena.opponent_id[first]
        opponent_returns[first] = result.opponent_episode_return[first]
        finished |= result.done
    return Evaluation(returns, opponent_ids, opponent_returns)
