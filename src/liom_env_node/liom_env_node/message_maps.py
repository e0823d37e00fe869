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
on the same observation: member k of a navigation family (:class:`SpeakingNavigators`). The
shipped navigators were trained in five pairs (2k, 2k+1), each agent learning to reach its goal
from its partner's messages (``liom train-opponents``, see the package README);
:class:`RandomNavigation` is the baseline they are tested against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from liom_env_node.opponents import OpponentFamily, OpponentMember
from liom_env_node.particles import MOVEMENTS
from liom_env_node.trained_policies import TrainedPolicies, load_policy_weights, shipped_weights
from liom_msgs_py.archive import ArchiveError

__all__ = [
    'HELD_OUT_MESSAGE_MAPS',
    'HELD_OUT_NAVIGATOR_WEIGHTS',
    'MESSAGE_MAPS',
    'NAVIGATOR_WEIGHTS',
    'OPPONENT_COLOUR',
    'MessageMaps',
    'RandomNavigation',
    'SpeakingNavigators',
    'double_speaker_listener_opponents',
    'speaker_listener_opponents',
    'speaker_maps',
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

HELD_OUT_MESSAGE_MAPS = np.array(
    [
        [0, 3, 1],
        [0, 4, 3],
        [1, 3, 0],
        [1, 3, 4],
        [1, 4, 2],
        [2, 0, 1],
        [2, 3, 1],
        [2, 3, 4],
        [4, 0, 1],
        [4, 1, 3],
    ],
    dtype=np.int64,
)
"""The held-out speakers' maps, which no training run meets: the first ten, in lexicographic order,
of the one-to-one colour->message maps that differ from every training map in at least two
colours (there are eleven), so that no held-out speaker is a training speaker with one word changed."""
HELD_OUT_MESSAGE_MAPS.setflags(write=False)

OPPONENT_COLOUR = slice(8, 11)
"""Where the one-hot goal colour sits in the double speaker-listener opponent's observation."""

NAVIGATOR_WEIGHTS = 'double_speaker_listener_navigators.npz'
"""Shipped weights of the ten trained navigators (member k navigates for opponent k)."""
HELD_OUT_NAVIGATOR_WEIGHTS = 'double_speaker_listener_held_out_navigators.npz'
"""The held-out opponents' navigators: trained like :data:`NAVIGATOR_WEIGHTS`, in five pairs that
speak with :data:`HELD_OUT_MESSAGE_MAPS`, from other seeds."""


def speaker_maps(opponent_set: str = 'training') -> NDArray[np.int64]:
    """The colour->message maps the speakers of ``opponent_set`` (training or held_out) speak with."""
    return HELD_OUT_MESSAGE_MAPS if opponent_set == 'held_out' else MESSAGE_MAPS


NAVIGATOR_OBSERVATION_DIM = 16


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


class RandomNavigation(OpponentFamily):
    """Moves uniformly at random, whichever member it serves: the baseline a trained navigator beats."""

    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Return (movement,) per copy."""
        return rng.integers(len(MOVEMENTS), size=(observation.shape[0], 1)), state


class SpeakingNavigators(OpponentFamily):
    """Double speaker-listener opponents: member k speaks with map k and moves as member k of ``navigation``.

    The action is (movement, message). The navigation family sees the member's whole observation
    and acts for every copy in one call.
    """

    def __init__(self, maps: MessageMaps, navigation: OpponentFamily) -> None:
        self.maps = maps
        self.navigation = navigation
        self.state_size = navigation.state_size

    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Return (movement, message) per copy and the navigators' next states."""
        movement, next_state = self.navigation.act_as(variant, observation, state, rng)
        return np.stack([movement[:, 0], self.maps.messages(variant, observation)], axis=1), next_state


def speaker_listener_opponents(maps: NDArray[np.int64] = MESSAGE_MAPS) -> tuple[OpponentMember, ...]:
    """Return one speaker-listener speaker per row of ``maps`` (the training set's by default), ids 0..9."""
    family = MessageMaps(maps)
    prefix = 'held-out-' if maps is HELD_OUT_MESSAGE_MAPS else ''
    return tuple(
        OpponentMember(
            id=k,
            name=f'{prefix}message-map-{k}',
            description=f'says {row[0]}/{row[1]}/{row[2]} for red/green/blue',
            policy=family.member(k),
        )
        for k, row in enumerate(maps)
    )


def double_speaker_listener_opponents(
    navigation: OpponentFamily | None = None, opponent_set: str = 'training'
) -> tuple[OpponentMember, ...]:
    """Return the ten double speaker-listener opponents, ids 0..9.

    Args:
        navigation: Member k's navigation is member k of this family; by default the trained
            navigators shipped with the package (:data:`NAVIGATOR_WEIGHTS`).
        opponent_set: ``held_out``: the held-out set instead, :data:`HELD_OUT_MESSAGE_MAPS` and, by
            default, the navigators of :data:`HELD_OUT_NAVIGATOR_WEIGHTS`.

    Raises:
        ArchiveError: The shipped weights are missing or damaged.
    """
    held_out = opponent_set == 'held_out'
    maps = speaker_maps(opponent_set)
    trained = navigation is None
    if navigation is None:
        file = HELD_OUT_NAVIGATOR_WEIGHTS if held_out else NAVIGATOR_WEIGHTS
        weights = load_policy_weights(shipped_weights(file), NAVIGATOR_OBSERVATION_DIM, (len(MOVEMENTS),))
        if weights.members != len(maps):
            msg = f'{file}: {weights.members} navigators, expected {len(maps)}'
            raise ArchiveError(msg)
        navigation = TrainedPolicies(weights)
    navigators = SpeakingNavigators(MessageMaps(maps, OPPONENT_COLOUR), navigation)
    moves = 'navigates as trained with its partner' if trained else 'navigates as given'
    prefix = 'held-out-' if held_out else ''
    return tuple(
        OpponentMember(
            id=k,
            name=f'{prefix}message-map-{k}+{"trained" if trained else "given"}-navigation',
            description=f'says {row[0]}/{row[1]}/{row[2]} for red/green/blue, {moves} (pair {k // 2})',
            policy=navigators.member(k),
        )
        for k, row in enumerate(maps)
    )
