"""Building blocks of ``visualization_msgs/MarkerArray`` views, shared by the arena and embedding views.

ROS-light: message classes only, no node. Every view is drawn in one plane (z = 0) of
:data:`FRAME_ID`, the fixed frame RViz starts with, so that neither RViz nor Foxglove needs a
transform. Each array starts with a DELETEALL marker: the next frame then replaces the previous
one whole, and an object that is gone (a collected food, an opponent no longer in the window)
disappears instead of lingering.
"""

from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

__all__ = [
    'FRAME_ID',
    'LINE_WIDTH',
    'TEXT_HEIGHT',
    'Rgba',
    'colour',
    'header',
    'line_marker',
    'marker_array',
    'point',
    'points_marker',
    'shape_marker',
    'text_marker',
]

FRAME_ID = 'map'
"""Frame of every view."""
TEXT_HEIGHT = 0.06
"""Height of a capital letter in labels, metres (views span about 2 m)."""
LINE_WIDTH = 0.008
"""Width of grid and goal lines, metres."""

Rgba = tuple[float, float, float, float]
"""A colour: red, green, blue, alpha, each in [0, 1]."""

_WHITE: Rgba = (1.0, 1.0, 1.0, 1.0)


def header(stamp_ns: int) -> Header:
    """The header of every marker of one frame: :data:`FRAME_ID` at ``stamp_ns``."""
    seconds, nanoseconds = divmod(int(stamp_ns), 1_000_000_000)
    return Header(stamp=Time(sec=seconds, nanosec=nanoseconds), frame_id=FRAME_ID)


def colour(rgba: Rgba) -> ColorRGBA:
    """A ``std_msgs/ColorRGBA`` of ``rgba``."""
    red, green, blue, alpha = rgba
    return ColorRGBA(r=float(red), g=float(green), b=float(blue), a=float(alpha))


def point(x: float, y: float, z: float = 0.0) -> Point:
    """A ``geometry_msgs/Point``."""
    return Point(x=float(x), y=float(y), z=float(z))


def shape_marker(
    stamp: Header,
    namespace: str,
    marker_id: int,
    kind: int,
    position: tuple[float, float],
    size: tuple[float, float, float],
    rgba: Rgba,
) -> Marker:
    """One SPHERE, CUBE or CYLINDER (``kind``) of ``size`` (x, y, z extents) centred on ``position``."""
    marker = _marker(stamp, namespace, marker_id, kind, rgba)
    marker.pose.position = point(*position)
    marker.scale.x, marker.scale.y, marker.scale.z = (float(s) for s in size)
    return marker


def text_marker(
    stamp: Header,
    namespace: str,
    marker_id: int,
    position: tuple[float, float],
    text: str,
    rgba: Rgba = _WHITE,
    height: float = TEXT_HEIGHT,
) -> Marker:
    """A label facing the viewer, centred on ``position`` (raised above the shapes it names)."""
    marker = _marker(stamp, namespace, marker_id, Marker.TEXT_VIEW_FACING, rgba)
    marker.pose.position = point(*position, z=0.1)
    marker.scale.z = float(height)
    marker.text = text
    return marker


def line_marker(
    stamp: Header,
    namespace: str,
    marker_id: int,
    corners: Sequence[tuple[float, float]],
    rgba: Rgba,
    width: float = LINE_WIDTH,
    strip: bool = False,
) -> Marker:
    """Segments between consecutive pairs of ``corners`` (LINE_LIST), or with ``strip`` one polyline.

    Raises:
        ValueError: Segments (not a strip) from an odd number of corners.
    """
    if not strip and len(corners) % 2:
        msg = f'line segments need pairs of corners, got {len(corners)} corners'
        raise ValueError(msg)
    marker = _marker(stamp, namespace, marker_id, Marker.LINE_STRIP if strip else Marker.LINE_LIST, rgba)
    marker.scale.x = float(width)
    marker.points = [point(*corner) for corner in corners]
    return marker


def points_marker(
    stamp: Header,
    namespace: str,
    marker_id: int,
    positions: Sequence[tuple[float, float]],
    colours: Sequence[Rgba],
    size: float,
) -> Marker:
    """POINTS of ``size`` metres, one colour each.

    Raises:
        ValueError: ``positions`` and ``colours`` differ in length.
    """
    if len(positions) != len(colours):
        msg = f'{len(positions)} points but {len(colours)} colours'
        raise ValueError(msg)
    marker = _marker(stamp, namespace, marker_id, Marker.POINTS, _WHITE)
    marker.scale.x = marker.scale.y = float(size)
    marker.points = [point(*position) for position in positions]
    marker.colors = [colour(rgba) for rgba in colours]
    return marker


def marker_array(stamp: Header, markers: Sequence[Marker]) -> MarkerArray:
    """One frame of a view: a DELETEALL marker, then ``markers``."""
    clear = Marker(header=stamp, action=Marker.DELETEALL)
    return MarkerArray(markers=[clear, *markers])


def _marker(stamp: Header, namespace: str, marker_id: int, kind: int, rgba: Rgba) -> Marker:
    # Orientation: identity quaternion (a zero quaternion is invalid and RViz refuses the marker).
    marker = Marker(header=stamp, ns=namespace, id=int(marker_id), type=kind, action=Marker.ADD)
    marker.pose.orientation.w = 1.0
    marker.color = colour(rgba)
    return marker
