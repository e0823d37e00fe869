"""A user environment plugged into LIOM on ROS 2: the worked example of the package README.

A *signaller* sees a secret symbol (0, 1 or 2, fixed for the episode) and sends a signal; the
*guesser*, which we control, sees only the signal and must name the symbol. Both are rewarded
when the guess is right. Which signal means which symbol depends on the signaller's codebook, so
the guesser has to work out who it is playing with: a small opponent-modelling task.

Select it anywhere an environment name is taken, e.g. ``--env
liom_env_node.example_environment:signal_game``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from liom_env_node.actions import check_agent_actions
from liom_env_node.environments import EnvironmentSpec
from liom_env_node.opponents import OpponentMember, OpponentPolicy, OpponentSet

__all__ = ['CODEBOOKS', 'Codebook', 'SignalGame', 'signal_game']

SYMBOLS = 3
HORIZON = 8
CODEBOOKS = ((0, 1, 2), (1, 2, 0), (2, 0, 1))
"""Signal each signaller sends for symbols 0, 1, 2."""


class SignalGame(ParallelEnv[str, NDArray[np.float32], int]):
    """The signal game as a PettingZoo ``ParallelEnv``.

    Observations: guesser ``[signal one-hot (3), t / horizon]`` (the signal of the previous step,
    zeros at t = 0); signaller ``[secret one-hot (3)]``. Actions: ``Discrete(3)`` for both.
    """

    def __init__(self) -> None:
        self.metadata = {'name': 'signal_game_v0', 'render_modes': [], 'is_parallelizable': True}
        self.possible_agents = ['guesser', 'signaller']
        self.agents = []
        self.render_mode = None
        self._observation_spaces = {
            'guesser': spaces.Box(0.0, 1.0, shape=(SYMBOLS + 1,), dtype=np.float32),
            'signaller': spaces.Box(0.0, 1.0, shape=(SYMBOLS,), dtype=np.float32),
        }
        self._action_space = spaces.Discrete(SYMBOLS)
        self._rng = np.random.default_rng()
        self._secret = 0
        self._signal: int | None = None
        self._t = 0

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """Return the agent's observation space."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """Return ``Discrete(3)``."""
        return self._action_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        """Draw a new secret."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._secret = int(self._rng.integers(SYMBOLS))
        self._signal = None
        self._t = 0
        return self._observations(), {agent: {} for agent in self.agents}

    def step(
        self, actions: dict[str, int]
    ) -> tuple[
        dict[str, NDArray[np.float32]], dict[str, float], dict[str, bool], dict[str, bool], dict[str, Any]
    ]:
        """Score the guess, pass the signal on, and end the episode at the horizon."""
        check_agent_actions(self.agents, actions, self.action_space)
        reward = float(actions['guesser'] == self._secret)
        self._signal = int(actions['signaller'])
        self._t += 1
        truncated = self._t >= HORIZON
        observations = self._observations()
        agents = list(self.agents)
        if truncated:
            self.agents = []
        return (
            observations,
            dict.fromkeys(agents, reward),
            dict.fromkeys(agents, False),
            dict.fromkeys(agents, truncated),
            {agent: {} for agent in agents},
        )

    def _observations(self) -> dict[str, NDArray[np.float32]]:
        guesser = np.zeros(SYMBOLS + 1, dtype=np.float32)
        if self._signal is not None:
            guesser[self._signal] = 1.0
        guesser[SYMBOLS] = self._t / HORIZON
        signaller = np.zeros(SYMBOLS, dtype=np.float32)
        signaller[self._secret] = 1.0
        return {'guesser': guesser, 'signaller': signaller}


class Codebook(OpponentPolicy):
    """A signaller that always sends ``codebook[secret]``."""

    def __init__(self, codebook: tuple[int, ...]) -> None:
        self.codebook = np.asarray(codebook, dtype=np.int64)

    def act(
        self, observation: NDArray[np.float32], state: NDArray[np.float32], rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Return (signal,) per copy."""
        return self.codebook[np.argmax(observation, axis=1)][:, None], state


def signal_game() -> EnvironmentSpec:
    """Return the spec that plugs the signal game into training and the env node."""
    return EnvironmentSpec(
        name='signal_game',
        make_reference=SignalGame,
        controlled_agent='guesser',
        opponent_agent='signaller',
        make_opponents=lambda: OpponentSet(
            [
                OpponentMember(
                    id=k, name=f'codebook-{k}', description=f'signals {book}', policy=Codebook(book)
                )
                for k, book in enumerate(CODEBOOKS)
            ]
        ),
        description='guess the secret from a signaller whose codebook you must work out',
    )
