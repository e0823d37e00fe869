"""The embedding view's core: the rolling window, its 2-D projection and the opponents' colours."""

from __future__ import annotations

import numpy as np
import pytest

from liom_msgs_py import AgentEmbeddingBatch, OpponentEpisodeBatch, StepKeys
from liom_trainer.embedding_view import (
    OPPONENT_PALETTE,
    UNKNOWN_OPPONENT,
    UNKNOWN_RGBA,
    EmbeddingWindow,
    opponent_colour,
)

LATENT = 8
ARENA = '/arena_0'


def embeddings(copy: list[int], episode: list[int], step: int, mean: np.ndarray) -> AgentEmbeddingBatch:
    keys = StepKeys(
        copy=np.asarray(copy, np.uint32),
        episode=np.asarray(episode, np.uint64),
        step=np.full(len(copy), step, np.uint32),
    )
    mean = np.asarray(mean, np.float32)
    return AgentEmbeddingBatch(arena=ARENA, keys=keys, mean=mean, log_var=np.zeros_like(mean))


def opponents(copy: list[int], episode: list[int], opponent: list[int]) -> OpponentEpisodeBatch:
    return OpponentEpisodeBatch(
        arena=ARENA,
        copy=np.asarray(copy, np.uint32),
        episode=np.asarray(episode, np.uint64),
        opponent_set='speaker_listener',
        opponent_id=np.asarray(opponent, np.uint32),
    )


@pytest.mark.parametrize('announced', ['before', 'after'])
def test_each_opponents_states_form_their_own_cluster(announced):
    rng = np.random.default_rng(0)
    centres = rng.normal(scale=3.0, size=(3, LATENT))
    window = EmbeddingWindow(episodes=30)
    # Copies 0..2 play episodes 0..3; the opponent of (copy, episode) is (copy + episode) % 3. The
    # env announces each round of episode starts in one message.
    rounds = [
        opponents([0, 1, 2], [episode] * 3, [(c + episode) % 3 for c in range(3)]) for episode in range(4)
    ]
    if announced == 'before':
        for batch in rounds:
            window.add_opponents(batch)
    for episode in range(4):
        for step in range(10):
            who = [(copy + episode) % 3 for copy in range(3)]
            mean = centres[who] + rng.normal(scale=0.05, size=(3, LATENT))
            window.add_embeddings(embeddings([0, 1, 2], [episode] * 3, step, mean))
    if announced == 'after':
        for batch in rounds:
            window.add_opponents(batch)
    points = window.points()
    assert points is not None
    assert points.episodes == 12
    assert points.position.shape == (120, 2)
    assert np.bincount(points.opponent_id).tolist() == [40, 40, 40]
    assert np.linalg.norm(points.position, axis=1).max() == pytest.approx(1.0)
    clusters = [points.position[points.opponent_id == k] for k in range(3)]
    spread = max(float(np.linalg.norm(c - c.mean(axis=0), axis=1).max()) for c in clusters)
    gap = min(
        float(np.linalg.norm(clusters[i].mean(axis=0) - clusters[j].mean(axis=0)))
        for i in range(3)
        for j in range(i + 1, 3)
    )
    assert spread < gap / 5
    assert 1 >= points.explained[0] >= points.explained[1] > 0


def test_the_projection_keeps_the_shape_of_embeddings_that_lie_in_a_plane():
    rng = np.random.default_rng(1)
    plane = np.linalg.qr(rng.normal(size=(LATENT, 2)))[0].T  # two orthonormal directions
    flat = rng.normal(size=(40, 2)) @ plane + rng.normal(size=LATENT)
    window = EmbeddingWindow(episodes=40)
    for row, mean in enumerate(flat):
        window.add_embeddings(embeddings([0], [row], 0, mean[None]))
    points = window.points()
    assert points is not None

    def distances(x: np.ndarray) -> np.ndarray:
        pairs: np.ndarray = np.linalg.norm(x[:, None] - x[None], axis=-1)
        return pairs[np.triu_indices(len(x), 1)]

    ratio = distances(points.position) / distances(flat.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-4)  # distances scaled alike: no distortion
    assert points.explained.sum() == pytest.approx(1.0)


def test_the_window_keeps_the_last_episodes_only():
    window = EmbeddingWindow(episodes=3)
    for episode in range(5):
        window.add_opponents(opponents([0], [episode], [episode]))
        for step in range(episode + 1):  # episode e has e + 1 states
            window.add_embeddings(embeddings([0], [episode], step, np.full((1, LATENT), episode + step)))
    points = window.points()
    assert points is not None
    assert points.episodes == 3
    assert sorted(points.opponent_id.tolist()) == [2] * 3 + [3] * 4 + [4] * 5


def test_without_the_privileged_topics_every_point_is_of_an_unknown_opponent():
    window = EmbeddingWindow(episodes=5)
    assert window.points() is None
    window.add_embeddings(embeddings([0], [0], 0, np.zeros((1, LATENT))))
    assert window.points() is None  # one state has no principal components
    window.add_embeddings(embeddings([0, 1], [0, 0], 1, np.eye(LATENT)[:2]))
    points = window.points()
    assert points is not None
    assert points.opponent_id.tolist() == [UNKNOWN_OPPONENT] * 3
    assert opponent_colour(UNKNOWN_OPPONENT) == UNKNOWN_RGBA


def test_opponents_have_distinct_colours_that_repeat_after_ten():
    colours = [opponent_colour(k) for k in range(10)]
    assert len(set(colours)) == 10
    assert UNKNOWN_RGBA not in colours
    assert opponent_colour(13) == OPPONENT_PALETTE[3]


def test_an_empty_window_is_refused():
    with pytest.raises(ValueError, match='an embedding window holds at least 1 episode, got 0'):
        EmbeddingWindow(episodes=0)
