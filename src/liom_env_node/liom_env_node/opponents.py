"""Opponent policies and the sets of ten that the controlled agent trains and is evaluated against.

An opponent maps its own observation o_-1 (and its own recurrent state, if it has one) to an
action a_-1, for a batch of environment copies at once. It never sees the controlled agent's
observation. An :class:`OpponentSet` holds the ten members of an environment, identified by ids
0..9.

Members that share one rule and differ only in parameters (the ten message maps, the four
foraging heuristics) can be written as one :class:`OpponentFamily`; the set then makes one call
per family and step instead of one per member.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    'FamilyMember',
    'OpponentFamily',
    'OpponentMember',
    'OpponentPolicy',
    'OpponentSet',
    'row_selection',
]


def row_selection(rows: NDArray[np.int64], copies: int) -> slice | NDArray[np.int64]:
    """Index for the copies in ``rows`` (sorted, distinct): a plain slice when they are all copies.

    One call that serves every copy then works on the arrays themselves, not on gathered copies.
    """
    return slice(None) if rows.shape[0] == copies else rows


class OpponentPolicy(ABC):
    """A batched opponent policy pi_-1(a_-1 | o_-1).

    ``state_size`` is the length of the policy's recurrent state per copy (0 for a policy without
    memory). A copy's state is :meth:`initial_state` at the start of each episode; the caller resets
    it, the policy only carries it forward.
    """

    state_size: int = 0

    def initial_state(self, copies: int) -> NDArray[np.float32]:
        """Return the state of ``copies`` copies at the start of an episode."""
        return np.zeros((copies, self.state_size), dtype=np.float32)

    @abstractmethod
    def act(
        self, observation: NDArray[np.float32], state: NDArray[np.float32], rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Choose actions for a batch of copies.

        Args:
            observation: The opponent's own observations, shape (copies, observation_dim).
            state: Recurrent state, shape (copies, state_size).
            rng: Generator for stochastic choices (the caller owns and seeds it).

        Returns:
            Actions of shape (copies, components) and the next recurrent state.
        """


class OpponentFamily(ABC):
    """Opponents that share one rule and differ in parameters, acting for any mix of them at once.

    ``variant[i]`` says which member of the family plays copy ``i``. Members are made with
    :meth:`member`.
    """

    state_size: int = 0

    def initial_state(self, copies: int) -> NDArray[np.float32]:
        """Return the state of ``copies`` copies at the start of an episode."""
        return np.zeros((copies, self.state_size), dtype=np.float32)

    @abstractmethod
    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Choose actions for a batch of copies, copy ``i`` played by member ``variant[i]``.

        Args and returns as :meth:`OpponentPolicy.act`, plus the variant per copy.
        """

    def member(self, variant: int) -> FamilyMember:
        """Return the policy of one member of the family."""
        return FamilyMember(self, variant)


class FamilyMember(OpponentPolicy):
    """One member of an :class:`OpponentFamily`, usable wherever a policy is."""

    def __init__(self, family: OpponentFamily, variant: int) -> None:
        self.family = family
        self.variant = variant
        self.state_size = family.state_size

    def act(
        self, observation: NDArray[np.float32], state: NDArray[np.float32], rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Act as this member for every copy."""
        variant = np.full(observation.shape[0], self.variant, dtype=np.int64)
        return self.family.act_as(variant, observation, state, rng)


@dataclass(frozen=True)
class _Group:
    """Copies that one call serves: a policy, or a family with the variant of each copy."""

    rows: NDArray[np.int64]
    policy: OpponentPolicy | None
    family: OpponentFamily | None
    variant: NDArray[np.int64]
    state_size: int


@dataclass(frozen=True)
class OpponentMember:
    """One of the opponents of an environment."""

    id: int
    """Index of the member in its set (0..9 for the built-in sets)."""
    name: str
    """Short name, e.g. ``message-map-3`` or ``H2``."""
    description: str
    """What the policy does, in one line."""
    policy: OpponentPolicy
    """The policy."""


class OpponentSet:
    """The opponents of one environment, with ids 0..K-1, acting batched per copy.

    Each copy plays against one member per episode; :meth:`act` groups the copies by member id and
    calls each member (or each family of members) once per step on its copies.
    """

    def __init__(self, members: Sequence[OpponentMember]) -> None:
        ids = [member.id for member in members]
        if ids != list(range(len(members))):
            msg = f'opponent ids must be 0..{len(members) - 1} in order, got {ids}'
            raise ValueError(msg)
        self.members = tuple(members)
        self.state_size = max((member.policy.state_size for member in members), default=0)
        # Ids only change at episode starts, so the grouping of copies by member is reused.
        self._grouped_ids: NDArray[np.int64] | None = None
        self._groups: list[_Group] = []

    def __len__(self) -> int:
        return len(self.members)

    @property
    def ids(self) -> tuple[int, ...]:
        """Ids of every member."""
        return tuple(member.id for member in self.members)

    def check_ids(self, ids: Sequence[int]) -> tuple[int, ...]:
        """Validate a selection of member ids and return it as a tuple.

        Raises:
            ValueError: The selection is empty or names an unknown id.
        """
        selected = tuple(int(i) for i in ids)
        if not selected:
            msg = 'select at least one opponent id'
            raise ValueError(msg)
        for member_id in selected:
            if not 0 <= member_id < len(self.members):
                msg = f'opponent id {member_id} does not exist: ids are 0..{len(self.members) - 1}'
                raise ValueError(msg)
        return selected

    def initial_state(self, copies: int) -> NDArray[np.float32]:
        """Return the state of ``copies`` copies at an episode start, wide enough for any member."""
        return np.zeros((copies, self.state_size), dtype=np.float32)

    def act(
        self,
        ids: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Let member ``ids[i]`` act on copy ``i``, for every copy.

        Args:
            ids: Member id per copy, shape (copies,).
            observation: Opponent observations, shape (copies, observation_dim).
            state: Recurrent states, shape (copies, state_size of the set).
            rng: Generator for stochastic members.

        Returns:
            Actions of shape (copies, components) and the next states.
        """
        actions: NDArray[np.int64] | None = None
        next_state = state.copy()
        for group in self._group(ids):
            rows, size = group.rows, group.state_size
            select = row_selection(rows, ids.shape[0])
            if group.family is not None:
                chosen, group_state = group.family.act_as(
                    group.variant, observation[select], state[select, :size], rng
                )
            else:
                assert group.policy is not None
                chosen, group_state = group.policy.act(observation[select], state[select, :size], rng)
            if actions is None:
                if isinstance(select, slice):
                    actions = chosen.astype(np.int64, copy=False)
                else:
                    actions = np.zeros((ids.shape[0], chosen.shape[1]), dtype=np.int64)
                    actions[rows] = chosen
            else:
                actions[select] = chosen
            next_state[select, :size] = group_state
        if actions is None:
            msg = 'no copies to act for'
            raise ValueError(msg)
        return actions, next_state

    def _group(self, ids: NDArray[np.int64]) -> list[_Group]:
        """Return the calls that serve every copy: one per family, one per member outside a family."""
        if self._grouped_ids is not None and np.array_equal(ids, self._grouped_ids):
            return self._groups
        present = [int(i) for i in np.unique(ids)]
        self.check_ids(present)
        groups = []
        families: dict[int, list[int]] = {}
        for member_id in present:
            policy = self.members[member_id].policy
            if isinstance(policy, FamilyMember):
                families.setdefault(id(policy.family), []).append(member_id)
            else:
                groups.append(
                    _Group(np.flatnonzero(ids == member_id), policy, None, ids[:0], policy.state_size)
                )
        for member_ids in families.values():
            rows = np.flatnonzero(np.isin(ids, member_ids))
            # Translate each copy's member id into the variant of the family that member is.
            variant_of = {m: self._family_member(m).variant for m in member_ids}
            variant = np.array([variant_of[int(m)] for m in ids[rows]], dtype=np.int64)
            family = self._family_member(member_ids[0]).family
            groups.append(_Group(rows, None, family, variant, family.state_size))
        self._groups = groups
        self._grouped_ids = ids.copy()
        return groups

    def _family_member(self, member_id: int) -> FamilyMember:
        policy = self.members[member_id].policy
        assert isinstance(policy, FamilyMember)
        return policy
