"""Level-based foraging, the reference environment: lbforaging 2.0.0's own simulation as PettingZoo.

The wrapped simulation is ``lbforaging.foraging.environment.ForagingEnv`` configured as the paper:
two players of level 1 or 2 on a 20x20 field with up to four foods, sight 4, 50 steps, no forced
cooperation and normalised rewards. Nothing of its rules is changed here. Two options: the sight
(:data:`FULL_SIGHT`, the field size, makes the field fully observable, as the environment id of
the authors' public code, ``Foraging-20x20-2p-4f-v0``, does), and ``relative`` observations, which
give the foods and the other player as offsets from the observing player (see
:func:`relative_to_self`).

Agents: ``agent_0`` (lbforaging's player 0) is the **controlled** agent, the one LIOM learns for;
``agent_1`` (player 1) is the **opponent**. Both act every step.

Actions (``Discrete(6)`` each): 0 NONE, 1 NORTH (row - 1), 2 SOUTH (row + 1), 3 WEST (col - 1),
4 EAST (col + 1), 5 LOAD. An action outside the space (e.g. 6, -1, a float, an array) is a
``ValueError`` naming agent, value and space. A move off the field or onto a food, or a LOAD with no
food 4-adjacent, is turned into NONE by lbforaging: that is a rule of the game, not an input error.
Moves are decided from the state at the start of the step; a player moves unless the other player
targets the same cell (a player that stays or loads targets its own cell; swapping places is
allowed). Loading is resolved after the moves.

Observation (18 float32 per agent, in the agent's own view window):

* ``[0:12]`` four food slots ``(row, col, level)``: the visible foods in row-major order of their
  field position, then unused slots ``(-1, -1, 0)``;
* ``[12:15]`` the observing player itself ``(row, col, level)``;
* ``[15:18]`` the other player ``(row, col, level)``, or ``(-1, -1, 0)`` when it is not visible.

Coordinates are relative to the view window, whose origin is ``max(position - 4, 0)`` per axis (so
the player itself sits at ``min(position, 4)``). A food is visible iff it lies inside the window
clipped to the field, rows and cols ``max(p - 4, 0) .. min(p + 4, 19)``. The other player is visible
iff ``0 <= its window coordinate <= 8`` on both axes; near the top or left edge this lbforaging
quirk reaches beyond the clipped window (a player at row 2 sees the other player at rows 0..8, but
food only at rows 0..6). With another sight, read it for 4; at :data:`FULL_SIGHT` every origin is
0, so coordinates are the field's own and everything is visible. With ``relative=True`` the same
observation passes through :func:`relative_to_self`.

Reward: when the LOADing players 4-adjacent to a food have levels summing to at least the food's
level, the food is collected and each of them receives
``level * food_level / (sum of their levels * total food level spawned this episode)``, so clearing
the field pays the team exactly 1 in total. Otherwise the reward is 0.

Episode end: lbforaging reports one ``done`` for both endings; here they are split so that learners
bootstrap correctly. ``terminated`` is true when all food has been collected (also if that happens
on step 50); ``truncated`` is true when step 50 is reached with food left. After either,
``agents`` is empty as PettingZoo requires.

The full simulation state can be exported and loaded as a :class:`ForagingState` (one copy here),
the same layout :class:`~liom_env_node.foraging_batched.BatchedLevelBasedForaging` uses.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from liom_env_node.actions import check_agent_actions
from liom_env_node.vector import CopyBatch

__all__ = [
    'ACTIONS',
    'FIELD_SIZE',
    'FOODS',
    'FULL_SIGHT',
    'MAX_EPISODE_STEPS',
    'MAX_PLAYER_LEVEL',
    'OBSERVATION_DIM',
    'PLAYERS',
    'SIGHT',
    'ForagingState',
    'LevelBasedForaging',
    'check_sight',
    'relative_to_self',
    'window_from_relative',
]

FIELD_SIZE = 20
"""Rows and columns of the field."""
FOODS = 4
"""Foods spawned per episode (lbforaging's ``max_num_food``)."""
PLAYERS = 2
"""Players on the field: the controlled agent and the opponent."""
MAX_PLAYER_LEVEL = 2
"""Player levels are drawn uniformly from 1..MAX_PLAYER_LEVEL."""
SIGHT = 4
"""View radius of a player, as the paper's text gives it."""
FULL_SIGHT = FIELD_SIZE
"""A view radius that shows the whole field from every cell."""
MAX_EPISODE_STEPS = 50
"""Step limit of an episode."""
ACTIONS = 6
"""NONE, NORTH, SOUTH, WEST, EAST, LOAD."""
OBSERVATION_DIM = 3 * FOODS + 3 * PLAYERS
"""Length of an agent's observation."""

_AGENTS = ('agent_0', 'agent_1')


def check_sight(sight: int) -> int:
    """Return ``sight`` if it is a whole number of cells in 1..:data:`FULL_SIGHT`.

    Raises:
        ValueError: It is not.
    """
    if isinstance(sight, bool) or not isinstance(sight, (int, np.integer)) or not 1 <= sight <= FULL_SIGHT:
        msg = f'sight must be a whole number of cells in 1..{FULL_SIGHT}, got {sight!r}'
        raise ValueError(msg)
    return int(sight)


def relative_to_self(observation: NDArray[np.float32]) -> NDArray[np.float32]:
    """Rewrite observations ``(..., 18)`` with every food and the other player relative to the observer.

    A present food slot ``(row, col, level)`` becomes ``(row - own row, col - own col, level)``, and
    so does a seen other player; absent and unseen slots (level 0) and the observer's own entries
    are kept. The paper describes the observation so ("its position and level as well as the
    relative position and level of each other agent and food"); at full sight lbforaging's window
    coordinates are the field's, which leaves a network to learn the subtraction itself.
    """
    return _shifted_by_own(observation, -1.0)


def window_from_relative(observation: NDArray[np.float32]) -> NDArray[np.float32]:
    """The inverse of :func:`relative_to_self`: back to lbforaging's window coordinates."""
    return _shifted_by_own(observation, 1.0)


def _shifted_by_own(observation: NDArray[np.float32], sign: float) -> NDArray[np.float32]:
    """A copy with ``sign`` times the observer's position added to every present food and player."""
    shifted = np.array(observation, dtype=np.float32, copy=True)
    own = shifted[..., 3 * FOODS : 3 * FOODS + 2] * np.float32(sign)
    for start in (*range(0, 3 * FOODS, 3), 3 * FOODS + 3):
        present = shifted[..., start + 2 : start + 3] > 0
        shifted[..., start : start + 2] += own * present
    return shifted


def _int64(value: Any, shape: tuple[int, ...], name: str) -> NDArray[np.int64]:
    array = np.array(value, dtype=np.int64)
    if array.shape != shape:
        msg = f'ForagingState.{name} has shape {array.shape}, expected {shape}'
        raise ValueError(msg)
    return array


@dataclass(frozen=True, eq=False)
class ForagingState(CopyBatch):
    """Full simulation state of a batch of level-based foraging copies (leading axis: copy).

    The constructor copies every array (as int64, ``game_over`` as bool) and checks the shapes
    against the copy count of ``step``. Foods are kept in canonical order: present foods sorted by
    (row, col), then absent slots at position (-1, -1) with level 0.

    A state is expected to be one the game can reach: foods where lbforaging spawns them (rows and
    cols 1..18, no two in a 3x3 square nor 2 apart in a row or column) and players on distinct free
    cells. Both environments rely on it (lbforaging's loading code, for one, never finds a food in
    row or column 0); neither checks the spacing.
    """

    player_position: NDArray[np.int64]
    """(row, col) of each player, shape (copies, 2, 2), players in ``possible_agents`` order."""
    player_level: NDArray[np.int64]
    """Level of each player, shape (copies, 2)."""
    food_position: NDArray[np.int64]
    """(row, col) of each food slot, shape (copies, 4, 2); (-1, -1) for an absent slot."""
    food_level: NDArray[np.int64]
    """Level of each food slot, shape (copies, 4); 0 means collected or never spawned."""
    food_spawned: NDArray[np.int64]
    """Total food level spawned at the start of the episode, shape (copies,)."""
    step: NDArray[np.int64]
    """Steps taken in the current episode, shape (copies,)."""
    game_over: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))
    """The episode has ended, shape (copies,); all false when not given."""

    def __post_init__(self) -> None:
        step = np.array(self.step, dtype=np.int64)
        if step.ndim != 1:
            msg = f'ForagingState.step has shape {step.shape}, expected (copies,)'
            raise ValueError(msg)
        copies = step.shape[0]
        game_over = np.zeros(copies, dtype=np.bool_) if np.size(self.game_over) == 0 else self.game_over
        game_over = np.array(game_over, dtype=np.bool_)
        if game_over.shape != (copies,):
            msg = f'ForagingState.game_over has shape {game_over.shape}, expected {(copies,)}'
            raise ValueError(msg)
        level = _int64(self.food_level, (copies, FOODS), 'food_level')
        position = _int64(self.food_position, (copies, FOODS, 2), 'food_position')
        # Stable sort on a row-major key, absent slots last, so that every producer of a state
        # (the reference reads foods off its field, the batched env keeps slots) agrees.
        key = np.where(level > 0, position[..., 0] * FIELD_SIZE + position[..., 1], FIELD_SIZE**2)
        order = np.argsort(key, axis=1, kind='stable')
        level = np.take_along_axis(level, order, axis=1)
        position = np.take_along_axis(position, order[..., None], axis=1)
        position[level == 0] = -1
        values = {
            'player_position': _int64(self.player_position, (copies, PLAYERS, 2), 'player_position'),
            'player_level': _int64(self.player_level, (copies, PLAYERS), 'player_level'),
            'food_position': position,
            'food_level': level,
            'food_spawned': _int64(self.food_spawned, (copies,), 'food_spawned'),
            'step': step,
            'game_over': game_over,
        }
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @property
    def copies(self) -> int:
        """Number of copies in the batch."""
        return int(self.step.shape[0])


class LevelBasedForaging(ParallelEnv[str, NDArray[np.float32], Any]):
    """Reference level-based foraging as a PettingZoo ``ParallelEnv`` (agents ``agent_0``, ``agent_1``).

    It steps lbforaging's ``ForagingEnv`` unchanged; see the module docstring for observations,
    actions, rewards and how episodes end.

    Args:
        sight: View radius of both players, 1..:data:`FULL_SIGHT`.
        relative: Observations relative to the observer (:func:`relative_to_self`).

    Raises:
        ValueError: ``sight`` is out of that range.
    """

    # A class attribute as PettingZoo's own environments have it; ParallelEnv declares it as an
    # instance variable, so it cannot be a ClassVar. Nothing mutates it.
    metadata: dict[str, Any] = {  # noqa: RUF012
        'name': 'level_based_foraging_v0',
        'render_modes': [],
        'is_parallelizable': True,
    }
    controlled_agent = 'agent_0'
    opponent_agent = 'agent_1'

    def __init__(self, sight: int = SIGHT, relative: bool = False) -> None:
        self.sight = check_sight(sight)
        self.relative = relative
        # Imported here: lbforaging registers ~1,000 gymnasium ids on import (0.2 s), a cost the
        # batched environment, which shares this module's constants, should not pay.
        from lbforaging.foraging.environment import ForagingEnv

        self._env = ForagingEnv(
            players=PLAYERS,
            min_player_level=1,
            max_player_level=MAX_PLAYER_LEVEL,
            min_food_level=1,
            max_food_level=None,
            field_size=(FIELD_SIZE, FIELD_SIZE),
            max_num_food=FOODS,
            sight=self.sight,
            max_episode_steps=MAX_EPISODE_STEPS,
            force_coop=False,
        )
        self.possible_agents = list(_AGENTS)
        self.agents: list[str] = []
        self.render_mode = None
        box = self._env.observation_space[0]
        if relative:
            # Offsets from the observer reach -19; the observer's own entries keep their bounds.
            low = box.low.copy()
            own = slice(3 * FOODS, 3 * FOODS + 3)
            offsets = np.ones(OBSERVATION_DIM, dtype=np.bool_)
            offsets[own] = False
            offsets[2::3] = False
            low[offsets] = 1 - FIELD_SIZE
            box = spaces.Box(low, box.high, dtype=box.dtype)
        # One space object per agent, so that seeding one agent's space leaves the other's alone.
        self.observation_spaces = {agent: copy.deepcopy(box) for agent in self.possible_agents}
        self.action_spaces = {agent: spaces.Discrete(ACTIONS) for agent in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """Return the observation space of ``agent`` (lbforaging's Box, float32, shape (18,))."""
        space: spaces.Space[Any] = self.observation_spaces[agent]
        return space

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """Return the action space of ``agent``: ``Discrete(6)``."""
        space: spaces.Space[Any] = self.action_spaces[agent]
        return space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        """Start an episode; the same ``seed`` gives the same episode, ``None`` continues the stream."""
        observations, _ = self._env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._by_agent(observations), {agent: {} for agent in self.possible_agents}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, NDArray[np.float32]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, Any],
    ]:
        """Step with one action per agent.

        Raises:
            ValueError: An agent's action is missing, has the wrong shape or type, or lies outside
                ``Discrete(6)``; or an action is given for an unknown agent.
            RuntimeError: The episode has ended (or never started); call :meth:`reset`.
        """
        if not self.agents:
            msg = 'the episode has ended (or not started): call reset() before step()'
            raise RuntimeError(msg)
        # Everything is checked before lbforaging sees an action: it would turn a bad one into NONE.
        check_agent_actions(self.agents, actions, self.action_space)
        observations, rewards, done, _, _ = self._env.step([int(actions[agent]) for agent in self.agents])
        terminated = bool(self._env.field.sum() == 0)
        truncated = bool(done) and not terminated
        if terminated or truncated:
            self.agents = []
        return (
            self._by_agent(observations),
            {agent: float(reward) for agent, reward in zip(self.possible_agents, rewards, strict=True)},
            dict.fromkeys(self.possible_agents, terminated),
            dict.fromkeys(self.possible_agents, truncated),
            {agent: {} for agent in self.possible_agents},
        )

    def observations(self) -> dict[str, NDArray[np.float32]]:
        """Return what each agent observes in the current state (e.g. after :meth:`set_state`)."""
        return self._by_agent(self._env._make_gym_obs())

    def close(self) -> None:
        """Release nothing: the reference renders nothing."""

    def get_state(self) -> ForagingState:
        """Export the complete simulation state as a batch of one copy.

        Raises:
            RuntimeError: The environment has not been reset or given a state yet.
        """
        env = self._env
        if env.players[0].position is None:
            msg = 'no state yet: call reset() or set_state() first'
            raise RuntimeError(msg)
        rows, cols = np.nonzero(env.field)
        food_position = np.full((1, FOODS, 2), -1, dtype=np.int64)
        food_level = np.zeros((1, FOODS), dtype=np.int64)
        food_position[0, : rows.size, 0] = rows
        food_position[0, : rows.size, 1] = cols
        food_level[0, : rows.size] = env.field[rows, cols]
        return ForagingState(
            player_position=np.array([[player.position for player in env.players]], dtype=np.int64),
            player_level=np.array([[player.level for player in env.players]], dtype=np.int64),
            food_position=food_position,
            food_level=food_level,
            food_spawned=np.array([env._food_spawned], dtype=np.int64),
            step=np.array([env.current_step], dtype=np.int64),
            game_over=np.array([bool(env._game_over)]),
        )

    def set_state(self, state: ForagingState) -> None:
        """Load a one-copy state; the episode continues from its step count.

        Players' positions and levels, the food field, the step count, the food level spawned and
        the game-over flag are replaced, lbforaging's valid moves are regenerated, and ``agents`` is
        restored (empty if the state is game over).

        Raises:
            ValueError: The state does not hold exactly one copy.
        """
        if state.copies != 1:
            msg = f'the reference holds one copy, got a state of {state.copies} copies'
            raise ValueError(msg)
        env = self._env
        env.field = np.zeros((FIELD_SIZE, FIELD_SIZE), dtype=np.int32)
        present = state.food_level[0] > 0
        rows, cols = state.food_position[0, present].T
        env.field[rows, cols] = state.food_level[0, present]
        for player, position, level in zip(
            env.players, state.player_position[0], state.player_level[0], strict=True
        ):
            # lbforaging holds positions as tuples (they key its collision table) and plain levels.
            player.setup((int(position[0]), int(position[1])), int(level), env.field_size)
            player.reward = 0
        env.current_step = int(state.step[0])
        env._food_spawned = np.int64(state.food_spawned[0])
        env._game_over = bool(state.game_over[0])
        env._gen_valid_moves()
        self.agents = [] if env._game_over else list(self.possible_agents)

    def _by_agent(self, observations: Sequence[NDArray[np.float32]]) -> dict[str, NDArray[np.float32]]:
        plain = {
            agent: np.asarray(obs, dtype=np.float32)
            for agent, obs in zip(self.possible_agents, observations, strict=True)
        }
        return {agent: relative_to_self(obs) for agent, obs in plain.items()} if self.relative else plain
