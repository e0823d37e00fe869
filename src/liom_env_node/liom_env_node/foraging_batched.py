"""Level-based foraging, batched: every copy stepped with NumPy array operations (no lbforaging).

Same rules, observation layout, rewards, episode ends and agents as the reference
:mod:`liom_env_node.foraging` (lbforaging 2.0.0 configured as the paper); this module
re-implements them over arrays with a leading copy axis, so that tests can hold the two side by side
through :class:`~liom_env_node.foraging.ForagingState`. Player 0 is the controlled agent
(``agent_0``), player 1 the opponent (``agent_1``).

A step, as lbforaging does it:

1. actions are checked against the state at the start of the step: a move is valid iff its target
   cell is on the field and holds no food, LOAD iff a food is 4-adjacent; an invalid action is NONE;
2. a player moves to its target unless the other player targets the same cell (staying and loading
   players target their own cell, so walking into a standing player fails; swaps succeed);
3. each food whose 4-adjacent LOADing players have levels summing to at least its level is
   collected, each of those players receiving ``level * food_level / (sum * food_spawned)``;
4. the episode terminates when no food is left, and is truncated at step 50 otherwise.

Initial states follow lbforaging's distribution: levels uniform in 1..2; player 0 uniform over the
field, player 1 uniform over the other cells; then four foods one after the other, each uniform over
the cells in rows/cols 1..18 that hold no player and have no earlier food in their 3x3 neighbourhood
or within 2 cells in the same row or column (the law lbforaging's draw-until-allowed loop yields),
with levels uniform in 1..(sum of both player levels); integers are drawn as ``floor(n * u)`` from
uniforms ``u``, uniform to within n / 2**53. Two lbforaging corner cases are left out: its
cap of 1,000 rejected draws, which cannot bind in practice (at most 41 of 324 cells are ever
blocked), and its check of new positions against the players' positions at the end of the previous
episode (stale state, not a rule of the game).

Initial states are drawn in blocks of :data:`POOL` from the environment's generator and handed out
as copies end, which keeps the cost of an auto-reset low; re-seeding (``reset(seed=...)``) or
replacing ``rng`` discards the block, so the same seed still gives the same episodes.

Cells are numbered row-major (``row * 20 + col``); the rules are applied through lookup tables over
cells, built once (the observation's once per sight) and read-only.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from liom_env_node.foraging import (
    ACTIONS,
    FIELD_SIZE,
    FOODS,
    MAX_EPISODE_STEPS,
    MAX_PLAYER_LEVEL,
    OBSERVATION_DIM,
    PLAYERS,
    SIGHT,
    ForagingState,
    check_sight,
    relative_to_self,
)
from liom_env_node.vector import BatchedEnv, EnvironmentSpaces

__all__ = ['FORAGING_SPACES', 'POOL', 'BatchedLevelBasedForaging']

FORAGING_SPACES = EnvironmentSpaces(
    controlled_observation_dim=OBSERVATION_DIM,
    opponent_observation_dim=OBSERVATION_DIM,
    controlled_action_sizes=(ACTIONS,),
    opponent_action_sizes=(ACTIONS,),
)
"""Both agents: 18-dim observation, 6 actions."""
POOL = 256
"""Initial states drawn at once (at least as many as copies are reset together)."""

_T = TypeVar('_T', bound=np.generic)

_SLOTS = 8
"""Food slots per copy: the 4 foods, then always-absent slots that pad a row of per-food flags to
8 bytes, so that "any food" is one 64-bit view instead of a slower reduction."""

_LOAD = 5
_SELF = 3 * FOODS
_OTHER = _SELF + 3
_CELLS = FIELD_SIZE * FIELD_SIZE
_ABSENT = _CELLS
"""Cell index of an absent food: one past the field, a column of False in the food tables."""
_INTERIOR = FIELD_SIZE - 2
"""Foods spawn in rows and cols 1..18."""


def _frozen(array: NDArray[_T]) -> NDArray[_T]:
    array.flags.writeable = False
    return array


_PAD_ONES = _frozen(np.ones(_SLOTS))


def _any_slot(flags: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Return whether any of the 8 contiguous slot flags on the last axis is set."""
    found: NDArray[np.bool_] = flags.view(np.uint64)[..., 0] != 0
    return found


def _coordinates() -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return the row and the column of every cell."""
    row, col = np.divmod(np.arange(_CELLS, dtype=np.int64), FIELD_SIZE)
    return _frozen(row), _frozen(col)


_ROW, _COL = _coordinates()
_COORD = _frozen(np.stack([_ROW, _COL], axis=1))
"""[cell]: (row, col)."""
_SPAWN_CELLS = _frozen(np.flatnonzero((_ROW >= 1) & (_ROW <= _INTERIOR) & (_COL >= 1) & (_COL <= _INTERIOR)))
"""Cells a food may spawn on (rows and cols 1..18), in row-major order."""


def _differences() -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return [from cell, to cell]: the row and the column difference."""
    return _ROW[None, :] - _ROW[:, None], _COL[None, :] - _COL[:, None]


def _own_view(sight: int) -> NDArray[np.int64]:
    """Return [cell]: a player's own window coordinates; its window origin is its position minus these."""
    own: NDArray[np.int64] = np.minimum(_COORD, sight)
    return own


def _window_coordinates(sight: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return [observer cell, cell]: the cell's row and column in the observer's view window."""
    d_row, d_col = _differences()
    own = _own_view(sight)
    return d_row + own[:, 0, None], d_col + own[:, 1, None]


def _with_absent_food(relation: NDArray[_T], absent: object) -> NDArray[_T]:
    """Extend a [player cell, food cell, ...] table with the entry for the absent food."""
    column = np.full((_CELLS, 1, *relation.shape[2:]), absent, dtype=relation.dtype)
    return np.concatenate([relation, column], axis=1)


def _move_targets() -> NDArray[np.int64]:
    """Return [cell, action]: the cell a move leads to, or -1 for NONE, LOAD and moves off the field."""
    delta = [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (0, 0)]
    table = np.full((_CELLS, ACTIONS), -1, dtype=np.int64)
    for action in range(1, 5):
        row, col = _ROW + delta[action][0], _COL + delta[action][1]
        on_field = (row >= 0) & (row < FIELD_SIZE) & (col >= 0) & (col < FIELD_SIZE)
        table[on_field, action] = (row * FIELD_SIZE + col)[on_field]
    return table


def _adjacency() -> NDArray[np.bool_]:
    """Return [player cell, food cell]: the two cells are 4-adjacent."""
    d_row, d_col = _differences()
    return _with_absent_food(np.abs(d_row) + np.abs(d_col) == 1, False)


def _visibility(sight: int) -> NDArray[np.bool_]:
    """Return [observer cell, food cell]: the food lies in the observer's window.

    For a cell on the field, clipping the window to the field changes nothing.
    """
    d_row, d_col = _differences()
    return _with_absent_food((np.abs(d_row) <= sight) & (np.abs(d_col) <= sight), False)


def _food_view(sight: int) -> NDArray[np.int8]:
    """Return [observer cell, food cell]: the food's window coordinates; (-1, -1) for no food."""
    window_row, window_col = _window_coordinates(sight)
    return _with_absent_food(np.stack([window_row, window_col], axis=-1).astype(np.int8), -1)


def _player_view(sight: int) -> NDArray[np.int8]:
    """Return [observer cell, other cell]: the player entries 12..17 of the observer's observation.

    They are the observer's own window coordinates, a 0 where its level goes, the other player's
    window coordinates, and 1 where the other's level goes; (-1, -1, 0) for an unseen other player.
    lbforaging shows the other player iff 0 <= its window coordinate <= 2 * sight, which near the
    top or left edge reaches past the clipped window that foods are limited to.
    """
    window_row, window_col = _window_coordinates(sight)
    seen = (window_row >= 0) & (window_row <= 2 * sight) & (window_col >= 0) & (window_col <= 2 * sight)
    own = np.broadcast_to(_own_view(sight)[:, None, :], (_CELLS, _CELLS, 2))
    other = np.where(seen[..., None], np.stack([window_row, window_col], axis=-1), -1)
    values = np.concatenate(
        [own, np.zeros((_CELLS, _CELLS, 1), dtype=np.int64), other, seen[..., None]], axis=-1
    )
    return values.astype(np.int8)


def _spawn_blocks() -> NDArray[np.bool_]:
    """Return [cell, spawn cell index]: a food on the cell rules out a later food on the spawn cell.

    That is its 3x3 square and the cells up to 2 away in its row and column (13 cells).
    """
    d_row, d_col = (np.abs(d[:, _SPAWN_CELLS]) for d in _differences())
    square = (d_row <= 1) & (d_col <= 1)
    cross = ((d_row == 0) & (d_col <= 2)) | ((d_col == 0) & (d_row <= 2))
    blocks: NDArray[np.bool_] = square | cross
    return blocks


def _compaction() -> NDArray[np.int64]:
    """Return, per 4-bit visibility pattern, the visible food slots in order, padded with slot 4."""
    table = np.full((2**FOODS, FOODS), FOODS, dtype=np.int64)
    for code in range(2**FOODS):
        shown = [slot for slot in range(FOODS) if code >> slot & 1]
        table[code, : len(shown)] = shown
    return table


_MOVE_TARGET = _frozen(_move_targets())
_ADJACENT = _frozen(_adjacency())
_FOOD_COORD = _frozen(np.concatenate([_COORD, [[-1, -1]]]))
"""[food cell]: (row, col), and (-1, -1) for the absent food."""
_SPAWN_BLOCKS = _frozen(_spawn_blocks())
_OCCUPIES = _frozen(np.arange(_CELLS)[:, None] == _SPAWN_CELLS[None, :])
"""[player cell, spawn cell index]: the player stands on that spawn cell."""
_COMPACT = _frozen(_compaction())
"""[visibility bits, slot]: which food slot (4 = the empty slot) fills each observation slot."""
_PLAYER_DRAW = _frozen(np.array([_CELLS, _CELLS - 1], dtype=np.int64))
_DRAWS = 2 * PLAYERS + FOODS + FOODS * _SPAWN_CELLS.size
"""Uniforms per initial state: player cells and levels, food levels, one score per spawn cell and food."""


@dataclass(frozen=True)
class _SightTables:
    """What a player at each cell observes, for one sight (read-only, shared by every instance)."""

    visible: NDArray[np.bool_]
    """[observer cell, food cell]: the food lies in the observer's window."""
    food_view: NDArray[np.int8]
    """[observer cell, food cell]: the food's window coordinates."""
    player_view: NDArray[np.int8]
    """[observer cell, other cell]: entries 12..17 of the observation (see :func:`_player_view`)."""


@functools.cache
def _sight_tables(sight: int) -> _SightTables:
    """Build (once per sight) the observation tables of ``sight``."""
    return _SightTables(
        visible=_frozen(_visibility(sight)),
        food_view=_frozen(_food_view(sight)),
        player_view=_frozen(_player_view(sight)),
    )


@dataclass(frozen=True)
class _InitialStates:
    """A block of initial states drawn ahead, copy-major."""

    cell: NDArray[np.int64]
    level: NDArray[np.int64]
    food_cell: NDArray[np.int64]
    food_level: NDArray[np.int64]


def _draw_initial_states(rng: np.random.Generator, count: int) -> _InitialStates:
    """Draw ``count`` independent initial states from lbforaging's spawn distribution."""
    # One generator call: integers come from uniforms as floor(u * n), uniform on 0..n-1 to within
    # n / 2**53, which avoids the per-call cost of Generator.integers.
    uniform = rng.random((count, _DRAWS))
    cell = (uniform[:, 0:2] * _PLAYER_DRAW).astype(np.int64)
    cell[:, 1] += cell[:, 1] >= cell[:, 0]
    level = (uniform[:, 2:4] * MAX_PLAYER_LEVEL).astype(np.int64) + 1
    # Food levels are i.i.d. given the player levels, so sorting the foods by cell keeps their law.
    food_level = (uniform[:, 4 : 4 + FOODS] * level.sum(axis=1, keepdims=True)).astype(np.int64) + 1
    score = uniform[:, 4 + FOODS :].reshape(count, FOODS, _SPAWN_CELLS.size)
    occupied = _OCCUPIES[cell]
    blocked = occupied[:, 0] | occupied[:, 1]
    food = np.empty((count, FOODS), dtype=np.int64)
    for slot in range(FOODS):
        # The arg-max of i.i.d. uniforms over the allowed cells is a uniform pick among them.
        pick = np.where(blocked, -1.0, score[:, slot]).argmax(axis=1)
        food[:, slot] = pick
        blocked |= _SPAWN_BLOCKS[_SPAWN_CELLS[pick]]
    food.sort(axis=1)  # spawn cells are row-major, so this is (row, col) order
    return _InitialStates(cell=cell, level=level, food_cell=_SPAWN_CELLS[food], food_level=food_level)


class BatchedLevelBasedForaging(BatchedEnv):
    """N copies of level-based foraging; the controlled agent is ``agent_0``, the opponent ``agent_1``.

    Args:
        copies: Number of copies stepped together.
        seed: Seed of the generator that draws every copy's initial states.
        sight: View radius of both players, as the reference's.
        relative: Observations relative to the observer, as the reference's.

    Raises:
        ValueError: ``sight`` is not in 1..:data:`~liom_env_node.foraging.FULL_SIGHT`.
    """

    controlled_agent = 'agent_0'
    opponent_agent = 'agent_1'

    def __init__(
        self, copies: int, seed: int | None = None, sight: int = SIGHT, relative: bool = False
    ) -> None:
        self.sight = check_sight(sight)
        self.relative = relative
        self._views = _sight_tables(self.sight)
        super().__init__(copies, FORAGING_SPACES, seed)
        # Player arrays are player-major (player, copy) so that each agent's observation rows come
        # out contiguous; food arrays are copy-major (copy, food).
        self._cell = np.zeros((PLAYERS, copies), dtype=np.int64)
        self._level = np.ones((PLAYERS, copies), dtype=np.int64)
        # Slots past the foods stay absent; the observation fills its unused slots from slot 4.
        self._food_cell = np.full((copies, _SLOTS), _ABSENT, dtype=np.int64)
        self._food_level = np.zeros((copies, _SLOTS), dtype=np.int64)
        self._food_spawned = np.ones(copies, dtype=np.int64)
        self._step = np.zeros(copies, dtype=np.int64)
        self._slot_base = np.arange(copies)[:, None] * _SLOTS
        self._pool: _InitialStates | None = None
        self._pool_rng: np.random.Generator | None = None
        self._pool_next = 0
        # Every copy holds a running episode from the start, so stepping before reset() is sound.
        self._reset_copies(np.ones(copies, dtype=np.bool_))

    def get_state(self) -> ForagingState:
        """Return a copy of the full state of every copy (foods in canonical order)."""
        return ForagingState(
            player_position=_COORD[self._cell.T],
            player_level=self._level.T,
            food_position=_FOOD_COORD[self._food_cell[:, :FOODS]],
            food_level=self._food_level[:, :FOODS],
            food_spawned=self._food_spawned,
            step=self._step,
            game_over=np.zeros(self.copies, dtype=np.bool_),
        )

    def set_state(self, state: ForagingState) -> None:
        """Load the full state of every copy; episode returns and lengths restart at 0.

        Raises:
            ValueError: The state has another number of copies, a copy whose episode is over (a
                batched copy always holds a running episode), or a player or food off the field.
        """
        if state.copies != self.copies:
            msg = f'state of {state.copies} copies does not fit {self.copies} copies'
            raise ValueError(msg)
        if state.game_over.any():
            copy = int(np.flatnonzero(state.game_over)[0])
            msg = f'copy {copy} of the state is game over; a batched copy must hold a running episode'
            raise ValueError(msg)
        present = state.food_level > 0
        if ((state.player_position < 0) | (state.player_position >= FIELD_SIZE)).any() or (
            ((state.food_position < 0) | (state.food_position >= FIELD_SIZE)).any(axis=-1) & present
        ).any():
            msg = f'a player or food position lies off the {FIELD_SIZE}x{FIELD_SIZE} field'
            raise ValueError(msg)
        # ForagingState keeps present foods sorted by (row, col), the order observations list them,
        # and absent ones at (-1, -1).
        position = state.player_position
        self._cell[:] = (position[..., 0] * FIELD_SIZE + position[..., 1]).T
        self._level[:] = state.player_level.T
        food = state.food_position
        self._food_cell[:, :FOODS] = np.where(present, food[..., 0] * FIELD_SIZE + food[..., 1], _ABSENT)
        self._food_level[:, :FOODS] = state.food_level
        self._food_spawned[:] = state.food_spawned
        self._step[:] = state.step
        self._restart_statistics()

    def _reset_copies(self, mask: NDArray[np.bool_]) -> None:
        rows = np.flatnonzero(mask)
        count = rows.size
        if count == 0:
            return
        pool = self._pool
        if pool is None or self._pool_rng is not self.rng or self._pool_next + count > pool.cell.shape[0]:
            pool = self._pool = _draw_initial_states(self.rng, max(count, POOL))
            self._pool_rng = self.rng
            self._pool_next = 0
        take = slice(self._pool_next, self._pool_next + count)
        self._pool_next += count
        self._cell[:, rows] = pool.cell[take].T
        self._level[:, rows] = pool.level[take].T
        self._food_cell[rows, :FOODS] = pool.food_cell[take]
        food_level = pool.food_level[take]
        self._food_level[rows, :FOODS] = food_level
        self._food_spawned[rows] = food_level.sum(axis=1)
        self._step[rows] = 0

    def _advance(
        self, action: NDArray[np.int64], opponent_action: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        chosen = np.concatenate([action.T, opponent_action.T])  # (player, copy)
        cell = self._cell
        level = self._level
        food_cell = self._food_cell
        food_level = self._food_level

        # Validity from the state at the start of the step; absent foods sit on no cell.
        target = _MOVE_TARGET[cell, chosen]  # -1: no move, or a move off the field
        adjacent = _ADJACENT[cell[:, :, None], food_cell[None]]  # (player, copy, slot)
        moving = (target >= 0) & ~_any_slot(target[:, :, None] == food_cell[None])
        loading = (chosen == _LOAD) & _any_slot(adjacent)

        # A player that does not move targets its own cell; with two players a move fails exactly
        # when both target one cell, and then neither moves.
        target = np.where(moving, target, cell)
        np.copyto(cell, target, where=target[0] != target[1])

        reward = np.zeros((PLAYERS, self.copies))
        if np.count_nonzero(loading):
            # Loaders did not move, so the adjacency above still holds for them. Spawn spacing (no
            # two foods in a 3x3 square nor 2 apart in a row or column) leaves every cell 4-adjacent
            # to at most one food, so a player loads at most one food and lbforaging's order of
            # popping loaders out of a set cannot matter.
            loaders = adjacent & loading[:, :, None]
            loader_level = loaders * level[:, :, None]
            load_level = loader_level[0] + loader_level[1]  # (copy, food)
            collected = (load_level >= food_level) & (load_level > 0)
            if np.count_nonzero(collected):
                paid = loaders & collected[None]
                numerator = level[:, :, None] * food_level[None]
                denominator = (load_level * self._food_spawned[:, None])[None]
                share = np.divide(numerator, denominator, out=np.zeros(paid.shape), where=paid)
                reward = share @ _PAD_ONES  # at most one non-zero term per player
                food_level[collected] = 0
                food_cell[collected] = _ABSENT

        self._step += 1
        terminated = ~_any_slot(food_level > 0)
        truncated = ~terminated & (self._step >= MAX_EPISODE_STEPS)
        return reward[0], reward[1], terminated, truncated

    def _observe(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        cell = self._cell  # (observer, copy)
        copies = self.copies
        views = self._views
        visible = views.visible[cell[:, :, None], self._food_cell[None, :, :FOODS]]  # (observer, copy, food)
        # Slot k of the observation shows the k-th visible food; the rest show the absent slot 4.
        code = np.packbits(visible, axis=-1, bitorder='little')[..., 0]
        slot = _COMPACT[code] + self._slot_base
        observation = np.empty((PLAYERS, copies, OBSERVATION_DIM), dtype=np.float32)
        foods = observation[:, :, :_SELF].reshape(PLAYERS, copies, FOODS, 3)  # a view
        foods[..., :2] = views.food_view[cell[:, :, None], self._food_cell.take(slot)]
        foods[..., 2] = self._food_level.take(slot)
        observation[:, :, _SELF:] = views.player_view[cell, cell[::-1]]
        observation[:, :, _SELF + 2] = self._level
        observation[:, :, _OTHER + 2] *= self._level[::-1]  # the table holds 1 where the other is seen
        if self.relative:
            observation = relative_to_self(observation)
        return observation[0], observation[1]
