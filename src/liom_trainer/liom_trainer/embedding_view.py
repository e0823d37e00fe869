"""The embedding view's core: an arena's recent mu(z), projected to 2-D and coloured by opponent.

ROS-free. The trainer node feeds one :class:`EmbeddingWindow` per arena from ``agent/embedding``
(mu(z_t) of each answered observation, computed by the agent from local information only) and
``opponent/episode`` (who plays each episode, privileged: the trainer sees it, the agent never
does). At each frame :meth:`EmbeddingWindow.points` refits the first two principal components on
the states of the window's episodes and returns where each state lands, with its episode's
opponent: when the encoder tells the opponents apart, each opponent's points gather in a cluster
of their own (the paper's Fig. 3). A point whose episode's opponent is not known (the arena does
not publish its privileged topics) has the opponent :data:`UNKNOWN_OPPONENT`.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from liom_msgs_py import AgentEmbeddingBatch, OpponentEpisodeBatch
from liom_trainer.projection import principal_components

__all__ = [
    'OPPONENT_PALETTE',
    'UNKNOWN_OPPONENT',
    'UNKNOWN_RGBA',
    'EmbeddingPoints',
    'EmbeddingWindow',
    'opponent_colour',
]

UNKNOWN_OPPONENT = -1
"""Opponent of a point whose episode's opponent was never announced."""

OPPONENT_PALETTE: tuple[tuple[float, float, float, float], ...] = tuple(
    (red / 255, green / 255, blue / 255, 1.0)
    for red, green, blue in (
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    )
)
"""Colour of opponent k: entry k mod 10 (matplotlib's ten categorical colours, as the renders use)."""
UNKNOWN_RGBA = (0.85, 0.85, 0.85, 0.6)
"""Colour of a point whose opponent is not known."""

_ANNOUNCED_PER_COPY = 4
"""Opponents kept per copy for episodes whose first embedding has not arrived yet."""

Episode = tuple[int, int]
"""(copy, episode)."""


def opponent_colour(opponent_id: int) -> tuple[float, float, float, float]:
    """The RGBA colour of an opponent's points (:data:`UNKNOWN_RGBA` for :data:`UNKNOWN_OPPONENT`)."""
    if opponent_id == UNKNOWN_OPPONENT:
        return UNKNOWN_RGBA
    return OPPONENT_PALETTE[opponent_id % len(OPPONENT_PALETTE)]


@dataclass(frozen=True)
class EmbeddingPoints:
    """The window's states in the plane of its first two principal components."""

    position: NDArray[np.float64]
    """(states, 2), scaled so that the farthest point from the centre lies at distance 1 (the view
    keeps its size while the window rolls)."""
    opponent_id: NDArray[np.int64]
    """(states,), :data:`UNKNOWN_OPPONENT` where not known."""
    explained: NDArray[np.float64]
    """Share of the states' variance along each of the two components."""
    episodes: int
    """Episodes the states come from."""


@dataclass
class _EpisodeRows:
    opponent: int
    means: list[NDArray[np.float32]] = field(default_factory=list)


class EmbeddingWindow:
    """mu(z) of the last ``episodes`` episodes of one arena (by first embedding received).

    Raises:
        ValueError: ``episodes`` is below 1.
    """

    def __init__(self, episodes: int) -> None:
        if episodes < 1:
            msg = f'an embedding window holds at least 1 episode, got {episodes}'
            raise ValueError(msg)
        self.episodes = episodes
        self._window: OrderedDict[Episode, _EpisodeRows] = OrderedDict()
        self._announced: dict[int, OrderedDict[int, int]] = {}

    def add_embeddings(self, batch: AgentEmbeddingBatch) -> None:
        """Add each row's mean to its episode; the oldest episodes leave the window."""
        keys = batch.keys
        for copy, episode, mean in zip(keys.copy.tolist(), keys.episode.tolist(), batch.mean, strict=True):
            key = (int(copy), int(episode))
            rows = self._window.get(key)
            if rows is None:
                announced = self._announced.get(key[0])
                opponent = UNKNOWN_OPPONENT if announced is None else announced.pop(key[1], UNKNOWN_OPPONENT)
                rows = self._window[key] = _EpisodeRows(opponent)
                while len(self._window) > self.episodes:
                    self._window.popitem(last=False)
            rows.means.append(mean)

    def add_opponents(self, batch: OpponentEpisodeBatch) -> None:
        """Note who plays each listed episode (before or after its embeddings arrive)."""
        for copy, episode, opponent in zip(
            batch.copy.tolist(), batch.episode.tolist(), batch.opponent_id.tolist(), strict=True
        ):
            key = (int(copy), int(episode))
            rows = self._window.get(key)
            if rows is not None:
                rows.opponent = int(opponent)
                continue
            announced = self._announced.setdefault(key[0], OrderedDict())
            announced[key[1]] = int(opponent)
            while len(announced) > _ANNOUNCED_PER_COPY:
                announced.popitem(last=False)

    def points(self) -> EmbeddingPoints | None:
        """The window's states projected on its first two principal components; ``None`` below 2 states."""
        means = [mean for rows in self._window.values() for mean in rows.means]
        if len(means) < 2:
            return None
        opponent = np.concatenate(
            [np.full(len(rows.means), rows.opponent, np.int64) for rows in self._window.values()]
        )
        data = np.stack(means)
        projection = principal_components(data, count=2)
        position = np.zeros((len(data), 2))
        projected = projection.apply(data)
        position[:, : projected.shape[1]] = projected  # a latent of width 1 has one component
        radius = float(np.linalg.norm(position, axis=1).max())
        if radius > 0:
            position /= radius
        explained = np.zeros(2)
        explained[: projection.explained.size] = projection.explained
        return EmbeddingPoints(position, opponent, explained, len(self._window))
