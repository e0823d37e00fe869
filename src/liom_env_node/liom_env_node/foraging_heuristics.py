"""The four heuristic foraging agents of Albrecht & Stone, as one batched family of opponents.

Each heuristic acts on its own 18-dim level-based foraging observation only (layout in
:mod:`liom_env_node.foraging`): four food slots ``(row, col, level)``, then itself, then the other
player, all in its view-window coordinates; level 0 marks an absent or unseen slot. The
*visible players* are itself plus the other player when that slot has a level.

A heuristic first picks a target among the visible foods it considers:

* **H1** goes to the visible food closest to itself;
* **H2** goes to the visible food closest to the centre of the visible players;
* **H3** goes to the closest visible food whose level is at most its own level;
* **H4** goes to the visible food closest to the centre of the visible players among the foods
  whose level is at most the sum of the visible players' levels.

The centre of the visible players is the mean of their positions rounded to the nearest cell
(``np.rint``, so halves go to the even cell). Distances are squared Euclidean; ties go to the
lowest food slot. Then it acts:

* target 4-adjacent (Manhattan distance 1): LOAD;
* otherwise a step towards it, trying first the row direction (NORTH if the target's row is
  smaller, SOUTH if larger), then the column direction (EAST if the target's column is larger,
  WEST if smaller), skipping a move whose next cell holds a visible food;
* no target, or every candidate move blocked: an action drawn uniformly from 0..5.

The heuristics are stateless; the random draws come from the generator the caller passes. Given
relative observations (:func:`~liom_env_node.foraging.relative_to_self`), a family built with
``relative=True`` maps them back to window coordinates first, so it acts exactly as on the
environment's plain observations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from liom_env_node.foraging import ACTIONS, FIELD_SIZE, FOODS, window_from_relative
from liom_env_node.opponents import OpponentFamily, OpponentMember

__all__ = [
    'HELD_OUT_HEURISTIC_RULES',
    'HEURISTIC_RULES',
    'ForagingHeuristics',
    'HeuristicRule',
    'heuristic_opponents',
    'heuristic_rules',
]

_NONE, _NORTH, _SOUTH, _WEST, _EAST, _LOAD = range(ACTIONS)
_SELF = 3 * FOODS
_OTHER = _SELF + 3


@dataclass(frozen=True)
class HeuristicRule:
    """How one heuristic chooses its target food."""

    name: str
    """Albrecht & Stone's name, H1..H4."""
    description: str
    """The rule in one line."""
    from_centre: bool
    """Measure distances from the centre of the visible players (else from itself)."""
    level_limit: Literal['any', 'own', 'team']
    """Foods that qualify: any, level <= own level, or level <= the visible players' summed levels."""


HEURISTIC_RULES = (
    HeuristicRule('H1', 'goes to the visible food closest to itself', from_centre=False, level_limit='any'),
    HeuristicRule(
        'H2',
        'goes to the visible food closest to the centre of the visible players',
        from_centre=True,
        level_limit='any',
    ),
    HeuristicRule(
        'H3',
        'goes to the closest visible food whose level is at most its own',
        from_centre=False,
        level_limit='own',
    ),
    HeuristicRule(
        'H4',
        "goes to the food closest to the players' centre that the visible players can load together",
        from_centre=True,
        level_limit='team',
    ),
)

HELD_OUT_HEURISTIC_RULES = (
    HeuristicRule(
        'H5',
        'goes to the closest visible food that the visible players can load together',
        from_centre=False,
        level_limit='team',
    ),
    HeuristicRule(
        'H6',
        "goes to the food closest to the players' centre whose level is at most its own",
        from_centre=True,
        level_limit='own',
    ),
)
"""The held-out opponents' heuristics: the two other pairings of where distances are measured
from and which foods qualify (H1-H4 take the other four)."""


def heuristic_rules(opponent_set: str = 'training') -> tuple[HeuristicRule, ...]:
    """The heuristics of ``opponent_set`` (training: H1-H4; held_out: H5, H6)."""
    return HELD_OUT_HEURISTIC_RULES if opponent_set == 'held_out' else HEURISTIC_RULES


# The rules are evaluated with table look-ups keyed by the offset of a food from the heuristic
# (a handful of array operations per step for all copies, whatever the mix of rules), because the
# opponent acts on every environment step. Window coordinates lie in -1..19, so an offset lies in
# -20..20 per axis and is keyed as (row + 20) * 41 + col + 20.
_REACH = FIELD_SIZE
_SPAN = 2 * _REACH + 1
_KEYS = _SPAN * _SPAN
_NO_TARGET = _KEYS
"""Key standing for no food: no target, blocks nothing, infinitely far."""
_KEY_CENTRE = _REACH * _SPAN + _REACH


def _key_weights() -> NDArray[np.float32]:
    """Return the (18, 4) matrix taking an observation to its food offsets' keys less _KEY_CENTRE."""
    weights = np.zeros((_OTHER + 3, FOODS), dtype=np.float32)
    for slot in range(FOODS):
        weights[3 * slot, slot] = _SPAN
        weights[3 * slot + 1, slot] = 1
    weights[_SELF] = -_SPAN
    weights[_SELF + 1] = -1
    weights.flags.writeable = False
    return weights


def _offsets() -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return the (row, col) offset of every key."""
    row, col = np.divmod(np.arange(_KEYS, dtype=np.int64), _SPAN)
    return row - _REACH, col - _REACH


def _squared_distances() -> NDArray[np.float32]:
    """Return, per key, the squared Euclidean length of its offset (infinite for no food)."""
    row, col = _offsets()
    table = np.append((row * row + col * col).astype(np.float32), np.float32(np.inf))
    table.flags.writeable = False
    return table


def _blocking_bits() -> NDArray[np.int64]:
    """Return, per food offset key, the bit ``1 << move`` of the move whose next cell it holds."""
    row, col = _offsets()
    bits = np.zeros(_KEYS + 1, dtype=np.int64)
    for move, (d_row, d_col) in ((_NORTH, (-1, 0)), (_SOUTH, (1, 0)), (_WEST, (0, -1)), (_EAST, (0, 1))):
        bits[:_KEYS][(row == d_row) & (col == d_col)] = 1 << move
    bits.flags.writeable = False
    return bits


def _decisions() -> NDArray[np.int64]:
    """Return the action per (target offset key, blocked-move bits); -1 asks for a random action."""
    table = np.full((_KEYS + 1, 1 << (_EAST + 1)), -1, dtype=np.int64)
    rows, cols = _offsets()
    for key, (row, col) in enumerate(zip(rows.tolist(), cols.tolist(), strict=True)):
        if abs(row) + abs(col) == 1:
            table[key] = _LOAD
            continue
        moves = []
        if row != 0:
            moves.append(_NORTH if row < 0 else _SOUTH)
        if col != 0:
            moves.append(_EAST if col > 0 else _WEST)
        for blocked in range(table.shape[1]):
            free = [move for move in moves if not blocked >> move & 1]
            if free:
                table[key, blocked] = free[0]
    table.flags.writeable = False
    return table


_KEY_WEIGHTS = _key_weights()
_SQUARED = _squared_distances()
_BLOCKING_BITS = _blocking_bits()
_DECISIONS = _decisions()


class ForagingHeuristics(OpponentFamily):
    """H1..H4 (or any rules of the same kind), member k following ``rules[k]``, batched over copies."""

    def __init__(self, rules: tuple[HeuristicRule, ...] = HEURISTIC_RULES, relative: bool = False) -> None:
        self.rules = rules
        self.relative = relative
        self._from_centre = np.array([rule.from_centre for rule in rules])
        self._own_limit = np.array([rule.level_limit == 'own' for rule in rules])
        self._team_limit = np.array([rule.level_limit == 'team' for rule in rules])

    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Choose one action per copy, copy ``i`` following rule ``variant[i]``.

        Args:
            variant: Rule index per copy.
            observation: The heuristics' own observations, shape (copies, 18), coordinates -1..19.
            state: Unused recurrent state, shape (copies, 0).
            rng: Generator for the random fallback action.

        Returns:
            Actions of shape (copies, 1) and the (empty) state.
        """
        if self.relative:
            observation = window_from_relative(observation)
        copies = observation.shape[0]
        food_level = observation[:, 2:_SELF:3]
        own_level, other_level = observation[:, _SELF + 2], observation[:, _OTHER + 2]
        # Keys of the food offsets from itself, as one product: (row - own row) * 41 + col - own col.
        key = (observation @ _KEY_WEIGHTS).astype(np.intp) + _KEY_CENTRE
        shown = np.where(food_level > 0, key, _NO_TARGET)

        # An unseen other player has level 0 in its slot, so the team level is then the own level.
        limit = np.where(self._own_limit[variant], own_level, np.float32(np.inf))
        limit = np.where(self._team_limit[variant], own_level + other_level, limit)
        candidate = np.where(food_level <= limit[:, None], shown, _NO_TARGET)
        distance = _SQUARED[candidate]
        from_centre = self._from_centre[variant]
        if from_centre.any():
            own = observation[:, _SELF : _SELF + 2]
            # The mean of one or two points: an unseen other player counts as a second self.
            partner = np.where((other_level > 0)[:, None], observation[:, _OTHER : _OTHER + 2], own)
            towards = (
                observation[:, :_SELF].reshape(copies, FOODS, 3)[..., :2]
                - np.rint((own + partner) / 2)[:, None]
            )
            from_centre_distance = np.where(candidate < _NO_TARGET, np.sum(towards * towards, axis=2), np.inf)
            distance = np.where(from_centre[:, None], from_centre_distance, distance)
        # First minimum, so ties go to the lowest slot; with no candidate, slot 0 holds _NO_TARGET.
        target = candidate[np.arange(copies), distance.argmin(axis=1)]
        blocked = np.bitwise_or.reduce(_BLOCKING_BITS[shown], axis=1)
        action = _DECISIONS[target, blocked]
        fallback = action < 0
        if fallback.any():
            action[fallback] = rng.integers(ACTIONS, size=int(fallback.sum()))
        return action[:, None], state


def heuristic_opponents(
    relative: bool = False, rules: tuple[HeuristicRule, ...] = HEURISTIC_RULES
) -> tuple[OpponentMember, ...]:
    """Return ``rules`` (H1..H4 by default) as opponent members with ids from 0.

    ``relative``: the members act on observations relative to the observer.
    """
    family = ForagingHeuristics(rules, relative=relative)
    return tuple(
        OpponentMember(k, rule.name, rule.description, family.member(k))
        for k, rule in enumerate(family.rules)
    )
