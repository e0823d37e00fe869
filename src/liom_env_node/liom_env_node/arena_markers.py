"""The live arena view: one copy of an arena drawn as a ``visualization_msgs/MarkerArray``.

ROS-light (message classes, no node): the env node publishes what :func:`arena_markers` builds from
the batched environment's state (``get_state``), so the picture is the simulation itself, not a
reconstruction from observations. Both kinds of environment are drawn on about [-1, 1]^2 of
:data:`~liom_env_node.markers.FRAME_ID`, one camera fits both. Namespaces:

Particle tasks (speaker-listener, double speaker-listener; positions are the simulation's):

* ``landmarks``: the red, green and blue landmarks (id = landmark index), spheres in their colour;
* ``agents``: both agents (id = the agent's index in the state), :data:`CONTROLLED_RGBA` for the
  controlled agent and :data:`OPPONENT_RGBA` for the opponent, ``labels`` naming each;
* ``goals``: a line from each agent that must reach a landmark to its goal, in the goal's colour
  (speaker-listener: the listener's; double speaker-listener: both agents');
* ``messages``: what each speaking agent said in its last step, as text (``says 3``, ``silent``
  before its first message).

Level-based foraging (a cell is :data:`CELL` metres, row 0 at the top, column 0 at the left):

* ``grid``: the 20 x 20 field;
* ``foods`` and ``food_levels``: each food left (id = food slot) and its level;
* ``agents`` and ``agent_levels``: both players and their levels, coloured as above;
* ``sight``: the controlled agent's view window (what its observation can show).

Both: ``caption``, one line with the copy, its episode, the step and (when the opponent's identity
may be shown) the opponent playing the episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from liom_env_node.arena import Arena
from liom_env_node.double_speaker_listener_batched import BatchedDoubleSpeakerListener
from liom_env_node.foraging import FIELD_SIZE, ForagingState
from liom_env_node.foraging_batched import BatchedLevelBasedForaging
from liom_env_node.markers import (
    Rgba,
    header,
    line_marker,
    marker_array,
    shape_marker,
    text_marker,
)
from liom_env_node.particle_batched import BatchedParticleEnv
from liom_env_node.particles import LANDMARK_RGBA, ParticleState
from liom_env_node.speaker_listener_batched import BatchedSpeakerListener
from liom_env_node.vector import BatchedEnv

__all__ = [
    'CELL',
    'CONTROLLED_RGBA',
    'FOOD_RGBA',
    'OPPONENT_RGBA',
    'ParticleRoles',
    'arena_markers',
    'cell_centre',
    'require_view',
]

CONTROLLED_RGBA: Rgba = (1.0, 0.8, 0.1, 1.0)
"""The controlled agent: gold."""
OPPONENT_RGBA: Rgba = (0.85, 0.3, 0.85, 1.0)
"""The opponent: magenta."""
FOOD_RGBA: Rgba = (0.55, 0.8, 0.3, 1.0)
"""Foods: apple green."""
_GRID_RGBA: Rgba = (0.5, 0.5, 0.5, 0.6)
_SIGHT_RGBA: Rgba = (*CONTROLLED_RGBA[:3], 0.6)

CELL = 0.1
"""Side of a foraging cell in metres: the 20 x 20 field spans [-1, 1]^2 like the particle tasks."""
_HALF_FIELD = FIELD_SIZE * CELL / 2
_AGENT_DIAMETER = 0.15  # mpe2's agent size, 0.075, is a radius
_LANDMARK_DIAMETER = 0.1  # a little above mpe2's 0.08, so that a landmark under an agent still shows
_FLAT = 0.02  # height of the foraging tiles
_LABEL_OFFSET = 0.13


@dataclass(frozen=True)
class ParticleRoles:
    """Which agents of a particle environment's state speak and which must reach a goal."""

    controlled: int
    """Index of the controlled agent in the state (the other one is the opponent)."""
    speakers: tuple[int, ...]
    """Agents whose messages are shown."""
    navigators: tuple[int, ...]
    """Agents whose goal is shown (the speaker of speaker-listener holds its listener's goal)."""


_PARTICLE_ROLES: dict[type[BatchedParticleEnv], ParticleRoles] = {
    BatchedSpeakerListener: ParticleRoles(controlled=1, speakers=(0,), navigators=(1,)),
    BatchedDoubleSpeakerListener: ParticleRoles(controlled=0, speakers=(0, 1), navigators=(0, 1)),
}


def require_view(env: BatchedEnv) -> None:
    """Check that ``env`` can be drawn.

    Raises:
        ValueError: It is not one of the built-in batched environments (a PettingZoo environment of
            the user's shows no state this module knows how to draw).
    """
    if type(env) not in _PARTICLE_ROLES and not isinstance(env, BatchedLevelBasedForaging):
        msg = (
            f'{type(env).__name__} has no arena view: markers are drawn for the batched '
            'speaker_listener, double_speaker_listener and level_based_foraging environments'
        )
        raise ValueError(msg)


def cell_centre(row: int, col: int) -> tuple[float, float]:
    """Where the centre of a foraging cell is drawn: x grows with the column, y falls with the row."""
    return (-_HALF_FIELD + (col + 0.5) * CELL, _HALF_FIELD - (row + 0.5) * CELL)


def arena_markers(arena: Arena, copy: int, stamp_ns: int, show_opponent: bool) -> MarkerArray:
    """One frame of the view of copy ``copy`` of ``arena``, as its environment stands now.

    ``show_opponent`` puts the opponent's id in the caption (the env node does when it publishes
    the privileged topics).

    Raises:
        ValueError: ``copy`` is not a copy of the arena, or its environment has no view
            (:func:`require_view`).
    """
    env = arena.env
    require_view(env)
    if not 0 <= copy < arena.copies:
        msg = f'copy {copy} is not in the arena (copies 0 to {arena.copies - 1})'
        raise ValueError(msg)
    stamp = header(stamp_ns)
    caption = f'copy {copy} | episode {int(arena.episode[copy])} | step {int(env.episode_step[copy])}'
    if show_opponent:
        caption += f' | opponent {int(arena.opponent_id[copy])}'
    if isinstance(env, BatchedLevelBasedForaging):
        markers = _foraging(stamp, env.get_state().select(copy), env.sight)
    else:
        assert isinstance(env, BatchedParticleEnv)
        names = _state_names(env, _PARTICLE_ROLES[type(env)])
        markers = _particles(stamp, env.get_state().select(copy), _PARTICLE_ROLES[type(env)], names)
    top = _HALF_FIELD + 0.15
    markers.append(text_marker(stamp, 'caption', 0, (0.0, top), caption))
    return marker_array(stamp, markers)


def _state_names(env: BatchedEnv, roles: ParticleRoles) -> tuple[str, str]:
    """The agents' labels in state order."""
    controlled = f'{env.controlled_agent} (controlled)'
    opponent = f'{env.opponent_agent} (opponent)'
    return (controlled, opponent) if roles.controlled == 0 else (opponent, controlled)


def _particles(
    stamp: Header, state: ParticleState, roles: ParticleRoles, names: tuple[str, str]
) -> list[Marker]:
    markers = []
    landmarks = state.landmark_position[0]
    for index, rgba in enumerate(LANDMARK_RGBA):
        centre = (float(landmarks[index, 0]), float(landmarks[index, 1]))
        size = (_LANDMARK_DIAMETER,) * 3
        markers.append(shape_marker(stamp, 'landmarks', index, Marker.SPHERE, centre, size, rgba))
    for agent, position in enumerate(state.agent_position[0]):
        x, y = (float(v) for v in position)
        rgba = CONTROLLED_RGBA if agent == roles.controlled else OPPONENT_RGBA
        size = (_AGENT_DIAMETER,) * 3
        markers.append(shape_marker(stamp, 'agents', agent, Marker.SPHERE, (x, y), size, rgba))
        markers.append(text_marker(stamp, 'labels', agent, (x, y + _LABEL_OFFSET), names[agent]))
        if agent in roles.navigators:
            goal = int(state.goal[0, agent])
            corners = [(x, y), (float(landmarks[goal, 0]), float(landmarks[goal, 1]))]
            markers.append(line_marker(stamp, 'goals', agent, corners, LANDMARK_RGBA[goal]))
        if agent in roles.speakers:
            message = state.message[0, agent]
            said = f'says {int(np.argmax(message))}' if message.any() else 'silent'
            markers.append(text_marker(stamp, 'messages', agent, (x, y - _LABEL_OFFSET), said))
    return markers


def _foraging(stamp: Header, state: ForagingState, sight: int) -> list[Marker]:
    edges = [-_HALF_FIELD + k * CELL for k in range(FIELD_SIZE + 1)]
    grid = []
    for edge in edges:
        grid += [(edge, -_HALF_FIELD), (edge, _HALF_FIELD), (-_HALF_FIELD, edge), (_HALF_FIELD, edge)]
    markers = [line_marker(stamp, 'grid', 0, grid, _GRID_RGBA)]
    tile = (0.8 * CELL, 0.8 * CELL, _FLAT)
    for slot, (cell, level) in enumerate(zip(state.food_position[0], state.food_level[0], strict=True)):
        if level > 0:
            centre = cell_centre(int(cell[0]), int(cell[1]))
            markers.append(shape_marker(stamp, 'foods', slot, Marker.CUBE, centre, tile, FOOD_RGBA))
            markers.append(text_marker(stamp, 'food_levels', slot, centre, str(int(level))))
    for player, (cell, level) in enumerate(zip(state.player_position[0], state.player_level[0], strict=True)):
        centre = cell_centre(int(cell[0]), int(cell[1]))
        rgba = CONTROLLED_RGBA if player == 0 else OPPONENT_RGBA
        markers.append(shape_marker(stamp, 'agents', player, Marker.CYLINDER, centre, tile, rgba))
        markers.append(text_marker(stamp, 'agent_levels', player, centre, str(int(level))))
    row, col = (int(v) for v in state.player_position[0, 0])
    top, bottom = max(row - sight, 0), min(row + sight, FIELD_SIZE - 1)
    left, right = max(col - sight, 0), min(col + sight, FIELD_SIZE - 1)
    x0, x1 = -_HALF_FIELD + left * CELL, -_HALF_FIELD + (right + 1) * CELL
    y0, y1 = _HALF_FIELD - top * CELL, _HALF_FIELD - (bottom + 1) * CELL
    window = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    markers.append(line_marker(stamp, 'sight', 0, window, _SIGHT_RGBA, strip=True))
    return markers
