"""Opponent policies and the sets of ten that the controlled agent trains and is evaluated against.

An opponent maps its own observation o_-1 (and its own recurrent state, if it has one) to an
action a_-1, for a batch of environment copies at once. It never sees the controlled agent's
observation. An :class:`OpponentSet` holds the ten members of an environment, identified by ids
0..9; a member whose policy is not shipped yet is a :class:`PendingOpponent`, which names what is
missing instead of acting.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    'OpponentMember',
    'OpponentPolicy',
    'OpponentSet',
    'PendingOpponent',
]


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


@dataclass(frozen=True)
class PendingOpponent:
    """A member of an opponent set whose policy is not available in this release."""

    reason: str
    """Why it cannot act yet, e.g. which trained weights it waits for."""


@dataclass(frozen=True)
class OpponentMember:
    """One of the opponents of an environment."""

    id: int
    """Index of the member in its set (0..9 for the built-in sets)."""
    name: str
    """Short name, e.g. ``message-map-3`` or ``H2``."""
    description: str
    """What the policy does, in one line."""
    policy: OpponentPolicy | PendingOpponent
    """The policy, or what it waits for."""


class OpponentSet:
    """The opponents of one environment, with ids 0..K-1, acting batched per copy.

    Each copy plays against one member per episode; :meth:`act` groups the copies by member id and
    calls each member once per step on its copies.
    """

    def __init__(self, members: Sequence[OpponentMember]) -> None:
        ids = [member.id for member in members]
        if ids != list(range(len(members))):
            msg = f'opponent ids must be 0..{len(members) - 1} in order, got {ids}'
            raise ValueError(msg)
        self.members = tuple(members)
        sizes = {member.policy.state_size for member in members if isinstance(member.policy, OpponentPolicy)}
        self.state_size = max(sizes, default=0)
        # Ids only change at episode starts, so the grouping of copies by member is reused.
        self._grouped_ids: NDArray[np.int64] | None = None
        self._groups: list[tuple[OpponentMember, NDArray[np.int64]]] = []

    def __len__(self) -> int:
        return len(self.members)

    @property
    def available_ids(self) -> tuple[int, ...]:
        """Ids of the members that can act."""
        return tuple(member.id for member in self.members if isinstance(member.policy, OpponentPolicy))

    def check_ids(self, ids: Sequence[int]) -> tuple[int, ...]:
        """Validate a selection of member ids and return it as a tuple.

        Raises:
            ValueError: The selection is empty, names an unknown id, or a member that cannot act yet.
        """
        selected = tuple(int(i) for i in ids)
        if not selected:
            msg = 'select at least one opponent id'
            raise ValueError(msg)
        for member_id in selected:
            if not 0 <= member_id < len(self.members):
                msg = f'opponent id {member_id} does not exist: ids are 0..{len(self.members) - 1}'
                raise ValueError(msg)
            policy = self.members[member_id].policy
            if isinstance(policy, PendingOpponent):
                msg = (
                    f'opponent {member_id} ({self.members[member_id].name}) is not available: {policy.reason}'
                )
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
        for member, rows in self._group(ids):
            policy = member.policy
            if isinstance(policy, PendingOpponent):
                msg = f'opponent {member.id} ({member.name}) is not available: {policy.reason}'
                raise ValueError(msg)
            chosen, member_state = policy.act(observation[rows], state[rows, : policy.state_size], rng)
            if actions is None:
                actions = np.zeros((ids.shape[0], chosen.shape[1]), dtype=np.int64)
            actions[rows] = chosen
            next_state[rows, : policy.state_size] = member_state
        if actions is None:
            msg = 'no copies to act for'
            raise ValueError(msg)
        return actions, next_state

    def _group(self, ids: NDArray[np.int64]) -> list[tuple[OpponentMember, NDArray[np.int64]]]:
        """Return (member, rows it plays) for every member that plays in ``ids``."""
        if self._grouped_ids is None or not np.array_equal(ids, self._grouped_ids):
            unknown = ids[(ids < 0) | (ids >= len(self.members))]
            if unknown.size:
                msg = f'opponent id {int(unknown[0])} does not exist: ids are 0..{len(self.members) - 1}'
                raise ValueError(msg)
            self._groups = [(self.members[int(i)], np.flatnonzero(ids == i)) for i in np.unique(ids)]
            self._grouped_ids = ids.copy()
        return self._groups
