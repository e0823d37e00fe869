"""Scripted speakers: ten fixed colour→message maps, also the messages of double speaker-listener opponents.

Opponent k always sends message ``MESSAGE_MAPS[k, colour]`` for the goal colour it sees (0 red,
1 green, 2 blue), for the whole episode. The maps are the ones of the authors' code (design
document, rows 1..10 = ids 0..9):

=====  ===  =====  ====
id     red  green  blue
=====  ===  =====  ====
0      0    1      2
1      1    2      3
2      1    0      3
3      3    0      4
4      0    2      4
5      4    3      2
6      3    2      1
7      2    4      0
8      3    4      1
9      2    1      0
=====  ===  =====  ====

In double speaker-listener an opponent also navigates. Its navigation part is a separate policy
on the same observation (:class:`SpeakingNavigators` holds one per member); until trained
navigators ship, :class:`RandomNavigation` fills that place.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from liom_env_node.opponents import OpponentFamily, OpponentMember, OpponentPolicy, row_selection
from liom_env_node.particles import MOVEMENTS

__all__ = [
    'MESSAGE_MAPS',
    'MessageMaps',
    'RandomNavigation',
    'SpeakingNavigators',
    'double_speaker_listener_opponents',
    'speaker_listener_opponents',
]

MESSAGE_MAPS = np.array(
    [
        [0, 1, 2],
        [1, 2, 3],
        [1, 0, 3],
        [3, 0, 4],
        [0, 2, 4],
        [4, 3, 2],
        [3, 2, 1],
        [2, 4, 0],
        [3, 4, 1],
        [2, 1, 0],
    ],
    dtype=np.int64,
)
MESSAGE_MAPS.setflags(write=False)

_COLOUR_SLICE = slice(8, 11)
"""Where the one-hot goal colour sits in the double speaker-listener opponent's observation."""


class MessageMaps(OpponentFamily):
    """The speakers: member k sends ``maps[k, colour]`` for the one-hot colour it observes.

    Args:
        maps: One row per member: the message index for red, green and blue.
        colour: Where the one-hot goal colour sits in the observation.
    """

    def __init__(self, maps: NDArray[np.int64] = MESSAGE_MAPS, colour: slice = slice(0, 3)) -> None:
        self.maps = np.asarray(maps, dtype=np.int64)
        self.colour = colour

    def messages(self, variant: NDArray[np.int64], observation: NDArray[np.float32]) -> NDArray[np.int64]:
        """Return the message of member ``variant[i]`` for row ``i``'s observed colour, shape (copies,)."""
        messages: NDArray[np.int64] = self.maps[variant, np.argmax(observation[:, self.colour], axis=1)]
        return messages

    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Return (message,) per copy."""
        return self.messages(variant, observation)[:, None], state


class RandomNavigation(OpponentPolicy):
    """Moves uniformly at random: the navigation part of an opponent that has no trained navigator."""

    def act(
        self, observation: NDArray[np.float32], state: NDArray[np.float32], rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Return (movement,) per copy."""
        return rng.integers(len(MOVEMENTS), size=(observation.shape[0], 1)), state


class SpeakingNavigators(OpponentFamily):
    """Double speaker-listener opponents: member k speaks with map k and moves with ``navigation[k]``.

    The action is (movement, message). Each navigation policy sees the member's whole observation
    and may be recurrent; members that share one navigation object are served by one call.
    """

    def __init__(self, maps: MessageMaps, navigation: Sequence[OpponentPolicy]) -> None:
        if len(navigation) != len(maps.maps):
            msg = f'{len(maps.maps)} message maps need as many navigation policies, got {len(navigation)}'
            raise ValueError(msg)
        self.maps = maps
        self.navigation = tuple(navigation)
        self.state_size = max(policy.state_size for policy in navigation)
        # Each distinct navigation object with the variants it serves, fixed at construction.
        distinct = {id(policy): policy for policy in self.navigation}.values()
        # (A lookup table per navigator: np.isin costs more than a navigation step for 10 copies.)
        self._served = [
            (policy, np.array([other is policy for other in self.navigation])) for policy in distinct
        ]

    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Return (movement, message) per copy and the navigators' next states."""
        movement = np.empty(observation.shape[0], dtype=np.int64)
        next_state = state.copy()
        for navigator, serves in self._served:
            size = navigator.state_size
            rows = np.flatnonzero(serves[variant])
            if rows.size:
                select = row_selection(rows, variant.shape[0])
                chosen, next_state[select, :size] = navigator.act(
                    observation[select], state[select, :size], rng
                )
                movement[select] = chosen[:, 0]
        return np.stack([movement, self.maps.messages(variant, observation)], axis=1), next_state


def speaker_listener_opponents() -> tuple[OpponentMember, ...]:
    """Return the ten speaker-listener speakers, ids 0..9."""
    maps = MessageMaps()
    return tuple(
        OpponentMember(
            id=k,
            name=f'message-map-{k}',
            description=f'says {row[0]}/{row[1]}/{row[2]} for red/green/blue',
            policy=maps.member(k),
        )
        for k, row in enumerate(MESSAGE_MAPS)
    )


def double_speaker_listener_opponents() -> tuple[OpponentMember, ...]:
    """Return the ten double speaker-listener opponents, ids 0..9 (navigation: random for now)."""
    navigators = SpeakingNavigators(
        MessageMaps(colour=_COLOUR_SLICE), [RandomNavigation()] * len(MESSAGE_MAPS)
    )
    return tuple(
        OpponentMember(
            id=k,
            name=f'message-map-{k}+random-navigation',
            description=f'says {row[0]}/{row[1]}/{row[2]} for red/green/blue, moves uniformly at random',
            policy=navigators.member(k),
        )
        for k, row in enumerate(MESSAGE_MAPS)
    )
