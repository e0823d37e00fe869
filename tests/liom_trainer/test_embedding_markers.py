"""The embedding view's markers, decoded: one point per state, in its opponent's colour."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from liom_trainer.embedding_markers import VIEW_CENTRE, embedding_markers
from liom_trainer.embedding_view import UNKNOWN_OPPONENT, EmbeddingPoints, opponent_colour


def test_every_state_is_a_point_where_the_projection_put_it_in_its_opponents_colour():
    rng = np.random.default_rng(3)
    position = rng.uniform(-1, 1, size=(30, 2))
    opponent = rng.choice([UNKNOWN_OPPONENT, 2, 7], size=30)
    points = EmbeddingPoints(position, opponent.astype(np.int64), np.array([0.61, 0.22]), episodes=6)
    array = deserialize_message(serialize_message(embedding_markers(points, 5, '/arena_3')), MarkerArray)
    assert array.markers[0].action == Marker.DELETEALL
    shown = {(m.ns, m.id): m for m in array.markers[1:]}
    cloud = shown[('embedding', 0)]
    assert cloud.type == Marker.POINTS
    drawn = np.array([[p.x, p.y] for p in cloud.points])
    np.testing.assert_allclose(drawn - VIEW_CENTRE, position)
    colours = [(c.r, c.g, c.b, c.a) for c in cloud.colors]
    for colour, who in zip(colours, opponent, strict=True):
        assert colour == pytest.approx(opponent_colour(int(who)))
    legend = {i: m.text for (ns, i), m in shown.items() if ns == 'legend'}
    assert legend == {UNKNOWN_OPPONENT: 'opponent unknown', 2: 'opponent 2', 7: 'opponent 7'}
    caption = shown[('caption', 0)].text
    assert caption.startswith('/arena_3: mu(z) of the last 6 episodes')
    assert 'PC 1 61%' in caption
    assert 'PC 2 22%' in caption
    frame = np.array([[p.x, p.y] for p in shown[('frame', 0)].points])
    assert np.all(drawn >= frame.min(axis=0))
    assert np.all(drawn <= frame.max(axis=0))
