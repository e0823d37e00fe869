"""Two opponent policies playing each other, one of them in the controlled agent's seat.

In environments whose two agents are alike (an :class:`~liom_env_node.environments.EnvironmentSpec`
with an ``opponent_layout``) an opponent policy can also take the controlled seat: it then reads
the controlled agent's observation reduced to the opponent's layout. This is how the RL-trained
opponents were trained (in pairs) and how their shipped weights are checked: each member against
its partner, and against its partner with one of them replaced by a random policy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_env_node.environments import EnvironmentSpec
from liom_env_node.opponents import OpponentPolicy
from liom_env_node.vector import BatchObservation, BatchStep

__all__ = ['PairResult', 'UniformRandomPolicy', 'play_pair']


@dataclass(frozen=True)
class PairResult:
    """One finished episode per copy."""

    returns: NDArray[np.float64]
    """Episode return of the (controlled seat, opponent seat) per episode, shape (episodes, 2)."""
    observations: NDArray[np.float32]
    """Every observation the opponent seat acted on, (steps * episodes, opponent_observation_dim)."""

    @property
    def team_return(self) -> NDArray[np.float64]:
        """Sum of the two agents' returns per episode."""
        total: NDArray[np.float64] = self.returns.sum(axis=1)
        return total


class UniformRandomPolicy(OpponentPolicy):
    """Every action component uniformly at random: the baseline a trained policy must beat."""

    def __init__(self, action_sizes: tuple[int, ...]) -> None:
        self.action_sizes = np.asarray(action_sizes, dtype=np.int64)

    def act(
        self, observation: NDArray[np.float32], state: NDArray[np.float32], rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Draw (copies, components) actions."""
        return rng.integers(self.action_sizes, size=(observation.shape[0], self.action_sizes.size)), state


def play_pair(
    spec: EnvironmentSpec,
    controlled_seat: OpponentPolicy,
    opponent_seat: OpponentPolicy,
    episodes: int,
    seed: int,
) -> PairResult:
    """Play ``episodes`` episodes (one per batched copy) of two policies against each other.

    Both policies carry their own recurrent state, reset at the start (every copy starts at once
    and plays one episode).

    Raises:
        ValueError: The environment has no ``opponent_layout`` or no batched implementation.
    """
    if spec.opponent_layout is None or spec.make_batched is None:
        msg = f'environment {spec.name!r} cannot seat an opponent policy in the controlled seat'
        raise ValueError(msg)
    layout = np.asarray(spec.opponent_layout, dtype=np.int64)
    env = spec.make_batched(episodes, seed)
    rng = np.random.default_rng([seed, 1])
    current: BatchObservation | BatchStep = env.reset(seed)
    states = [controlled_seat.initial_state(episodes), opponent_seat.initial_state(episodes)]
    returns = np.zeros((episodes, 2))
    finished = np.zeros(episodes, np.bool_)
    seen: list[NDArray[np.float32]] = []
    while not finished.all():
        seen.append(current.opponent_observation[~finished])
        action, states[0] = controlled_seat.act(current.observation[:, layout], states[0], rng)
        opponent_action, states[1] = opponent_seat.act(current.opponent_observation, states[1], rng)
        result = env.step(action, opponent_action)
        first = result.done & ~finished
        returns[first, 0] = result.episode_return[first]
        returns[first, 1] = result.opponent_episode_return[first]
        finished |= result.done
        current = result
    return PairResult(returns, np.concatenate(seen))
