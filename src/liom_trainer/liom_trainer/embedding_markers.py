"""The embedding view as a ``visualization_msgs/MarkerArray`` (ROS-light: message classes, no node).

Drawn beside the arena view (which spans [-1, 1]^2 of the same frame), inside the square of side 2
centred on :data:`VIEW_CENTRE`, so one top-down camera shows both. Namespaces:

* ``embedding``: one point per state of the window, at its principal-component coordinates,
  coloured by its episode's opponent (:func:`~liom_trainer.embedding_view.opponent_colour`);
* ``legend``: one line per opponent present (id = the opponent id, ``-1`` for unknown), in its colour;
* ``frame``: the square the points lie in;
* ``caption``: the arena, the episodes and the variance each component explains.
"""

from __future__ import annotations

from visualization_msgs.msg import MarkerArray

from liom_env_node.markers import TEXT_HEIGHT, header, line_marker, marker_array, points_marker, text_marker
from liom_trainer.embedding_view import UNKNOWN_OPPONENT, EmbeddingPoints, opponent_colour

__all__ = ['POINT_SIZE', 'VIEW_CENTRE', 'embedding_markers']

VIEW_CENTRE = (2.5, 0.0)
"""Centre of the embedding view in the views' frame: right of the arena view."""
POINT_SIZE = 0.025
"""Side of each point, metres."""

_FRAME_RGBA = (0.5, 0.5, 0.5, 0.6)


def embedding_markers(points: EmbeddingPoints, stamp_ns: int, arena: str) -> MarkerArray:
    """One frame of the embedding view of ``arena``."""
    stamp = header(stamp_ns)
    cx, cy = VIEW_CENTRE
    positions = [(cx + float(x), cy + float(y)) for x, y in points.position]
    colours = [opponent_colour(int(opponent)) for opponent in points.opponent_id]
    markers = [points_marker(stamp, 'embedding', 0, positions, colours, POINT_SIZE)]
    corners = [(cx - 1, cy + 1), (cx + 1, cy + 1), (cx + 1, cy - 1), (cx - 1, cy - 1), (cx - 1, cy + 1)]
    markers.append(line_marker(stamp, 'frame', 0, corners, _FRAME_RGBA, strip=True))
    for row, opponent in enumerate(sorted(set(points.opponent_id.tolist()))):
        name = 'opponent unknown' if opponent == UNKNOWN_OPPONENT else f'opponent {opponent}'
        place = (cx + 1.3, cy + 0.9 - 1.5 * TEXT_HEIGHT * row)
        markers.append(text_marker(stamp, 'legend', opponent, place, name, opponent_colour(opponent)))
    first, second = points.explained
    caption = (
        f'{arena}: mu(z) of the last {points.episodes} episodes, '
        f'PC 1 {first:.0%} and PC 2 {second:.0%} of the variance'
    )
    markers.append(text_marker(stamp, 'caption', 0, (cx, cy + 1.15), caption))
    return marker_array(stamp, markers)
