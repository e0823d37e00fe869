"""What one step of a recorded episode looks like, drawn from what the bag holds and nothing else.

A bag holds observations and actions, not the simulator's state, so each scene shows what the
observations determine (``docs/bags.md`` describes every element):

* **Particle tasks.** The observations give the landmarks relative to the controlled agent, never
  absolute positions, and the landmarks do not move within an episode. The scene is therefore drawn
  in the landmarks' frame: its origin is the centroid of the three landmarks, which puts every
  landmark and agent where it was relative to the others (the absolute offset of the whole scene is
  not recorded). Goals and messages come from the observations and actions that carry them; what
  only the opponent's privileged streams carry is drawn when the bag holds them.
* **Level-based foraging.** An observation lists what the agent sees inside its 9 x 9 view window,
  in window coordinates; where that window lies on the 20 x 20 field is not recorded (the agent sits
  at min(position, 4) of its window). The scene is the controlled agent's window with its foods
  and the other agent when visible, and beside it the opponent's own window when the bag holds the
  opponent's observations.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle, Rectangle
from numpy.typing import NDArray

from liom_env_node.foraging import FIELD_SIZE, FOODS, SIGHT, window_from_relative
from liom_env_node.particles import LANDMARK_RGBA, MOVEMENTS
from liom_trainer.bag_steps import BagSteps

__all__ = ['SCENES', 'Scene', 'scene_for']

AGENT_COLOUR = 'black'
OPPONENT_COLOUR = 'tab:orange'
FORAGING_ACTIONS = ('none', 'north', 'south', 'west', 'east', 'load')
MARGIN = 0.25
"""Room around the particle scene's extent, in environment units."""

Draw = Callable[[Sequence[Axes], BagSteps, int], None]


@dataclass(frozen=True)
class Scene:
    """How to draw an environment's steps, one episode's rows at a time."""

    name: str
    observation_width: int
    """The controlled agent's observation width the scene reads."""
    panels: Callable[[BagSteps], int]
    """How many axes side by side the scene needs for these rows."""
    draw: Draw
    """Draw row ``index`` of one episode's rows on the panels (earlier rows give the trails)."""


# --- particle tasks ---------------------------------------------------------------------


@dataclass(frozen=True)
class _LandmarkFrame:
    """An episode's rows in the landmarks' frame (origin: the centroid of the three landmarks)."""

    landmarks: NDArray[np.float64]
    """(rows, 3, 2)."""
    agent: NDArray[np.float64]
    """The controlled agent, (rows, 2)."""
    centroid: NDArray[np.float64]
    """The landmarks' centroid relative to the controlled agent, (rows, 2)."""

    @classmethod
    def of(cls, observation: NDArray[np.float32]) -> _LandmarkFrame:
        """From observations whose values 2..7 are the landmarks minus the agent's position."""
        relative = np.asarray(observation[:, 2:8], np.float64).reshape(-1, 3, 2)
        centroid = relative.mean(axis=1)
        return cls(relative - centroid[:, None, :], -centroid, centroid)

    def place(self, offset: NDArray[np.float32]) -> NDArray[np.float64]:
        """Positions given relative to the controlled agent, (rows, 2), in this frame."""
        return np.asarray(offset, np.float64) - self.centroid


def _set_extent(axes: Axes, *points: NDArray[np.float64]) -> None:
    """Square limits around every point, the same for each frame of the episode."""
    every = np.concatenate([p.reshape(-1, 2) for p in points])
    low, high = every.min(axis=0) - MARGIN, every.max(axis=0) + MARGIN
    centre, half = (low + high) / 2, float((high - low).max()) / 2
    axes.set_xlim(centre[0] - half, centre[0] + half)
    axes.set_ylim(centre[1] - half, centre[1] + half)
    axes.set_aspect('equal')
    axes.set_xlabel("x - landmarks' centroid", fontsize=8)
    axes.set_ylabel("y - landmarks' centroid", fontsize=8)
    axes.tick_params(labelsize=7)


def _one_hot(values: NDArray[np.float32]) -> int | None:
    """The index a one-hot row marks; ``None`` for a row of zeros (no message yet)."""
    return int(values.argmax()) if values.max() > 0 else None


def _message(index: int | None) -> str:
    return 'none' if index is None else f'm{index}'


def _title(axes: Axes, steps: BagSteps, index: int, what: str) -> None:
    opponent = f', opponent {steps.opponent_id[index]}' if steps.has_opponent_id[index] else ''
    axes.set_title(
        f'{steps.arena[index]} copy {steps.copy[index]} episode {steps.episode[index]}{opponent}\n'
        f't = {steps.step[index]}   {what}   r = {steps.reward[index]:.3f}',
        fontsize=9,
    )


def _draw_landmarks(axes: Axes, landmarks: NDArray[np.float64]) -> None:
    for position, colour in zip(landmarks, LANDMARK_RGBA, strict=True):
        axes.add_patch(Circle((position[0], position[1]), 0.06, color=colour, alpha=0.8))


def _goal_ring(axes: Axes, landmark: NDArray[np.float64], colour: str, label: str) -> None:
    axes.add_patch(Circle((landmark[0], landmark[1]), 0.13, fill=False, edgecolor=colour, linewidth=2))
    axes.annotate(label, (landmark[0], landmark[1] + 0.15), ha='center', fontsize=7, color=colour)


def _agent(axes: Axes, trail: NDArray[np.float64], move: int | None, colour: str, label: str) -> None:
    """The trail so far, the agent where it is, and an arrow along the movement it chose."""
    axes.plot(trail[:, 0], trail[:, 1], color=colour, linewidth=1, alpha=0.6)
    here = trail[-1]
    axes.plot([here[0]], [here[1]], 'o', color=colour, markersize=7)
    axes.annotate(label, (here[0], here[1] - 0.12), ha='center', va='top', fontsize=7, color=colour)
    direction = np.zeros(2) if move is None else MOVEMENTS[move] * 0.15
    if direction.any():
        axes.annotate(
            '',
            xy=(here[0] + direction[0], here[1] + direction[1]),
            xytext=(here[0], here[1]),
            arrowprops={'arrowstyle': '->', 'color': colour},
        )


def _draw_speaker_listener(panels: Sequence[Axes], steps: BagSteps, index: int) -> None:
    """The listener (the controlled agent), the landmarks, and the goal if the speaker's view was recorded."""
    axes = panels[0]
    frame = _LandmarkFrame.of(steps.observation)
    _draw_landmarks(axes, frame.landmarks[index])
    said = ''
    if steps.has_opponent[index]:  # the speaker's observation is the goal's colour
        goal = _one_hot(steps.opponent_observation[index, :3])
        if goal is not None:
            _goal_ring(axes, frame.landmarks[index, goal], AGENT_COLOUR, 'goal')
        said = f'   speaker says {_message(int(steps.opponent_action[index, 0]))}'
    _agent(axes, frame.agent[: index + 1], int(steps.action[index, 0]), AGENT_COLOUR, 'listener')
    heard = _message(_one_hot(steps.observation[index, 8:13]))
    _title(axes, steps, index, f'heard {heard}{said}')
    _set_extent(axes, frame.landmarks, frame.agent)


def _draw_double_speaker_listener(panels: Sequence[Axes], steps: BagSteps, index: int) -> None:
    """Both agents, the landmarks and the goals the observations name."""
    axes = panels[0]
    frame = _LandmarkFrame.of(steps.observation)
    other = frame.place(steps.observation[:, 8:10])
    _draw_landmarks(axes, frame.landmarks[index])
    # Each agent observes the colour of the other one's goal.
    other_goal = _one_hot(steps.observation[index, 10:13])
    if other_goal is not None:
        _goal_ring(axes, frame.landmarks[index, other_goal], OPPONENT_COLOUR, "opponent's goal")
    opponent_move = None
    if steps.has_opponent[index]:
        own_goal = _one_hot(steps.opponent_observation[index, 8:11])
        if own_goal is not None:
            _goal_ring(axes, frame.landmarks[index, own_goal], AGENT_COLOUR, 'goal')
        opponent_move = int(steps.opponent_action[index, 0])
    _agent(axes, frame.agent[: index + 1], int(steps.action[index, 0]), AGENT_COLOUR, 'agent')
    _agent(axes, other[: index + 1], opponent_move, OPPONENT_COLOUR, 'opponent')
    said = _message(int(steps.action[index, 1]))
    heard = _message(_one_hot(steps.observation[index, 13:18]))
    _title(axes, steps, index, f'says {said}   heard {heard}')
    _set_extent(axes, frame.landmarks, frame.agent, other)


# --- level-based foraging ---------------------------------------------------------------


def _window(
    axes: Axes, observation: NDArray[np.float32], who: str, colour: str, other_colour: str, window: int
) -> None:
    """One agent's view window (``window`` cells a side): foods, itself and the other agent if visible."""
    axes.set_xlim(-0.5, window - 0.5)
    axes.set_ylim(window - 0.5, -0.5)  # row 0 at the top, as lbforaging counts rows
    axes.set_aspect('equal')
    # A labelled tick per cell crowds the full field's 20 cells, and matplotlib makes each tick
    # an artist of its own (most of a frame's drawing time there); the cells' edges are two
    # line collections instead.
    ticks = range(0, window, 1 if window <= 10 else 5)
    axes.set_xticks(ticks)
    axes.set_yticks(ticks)
    axes.tick_params(labelsize=6)
    edges = np.arange(window + 1) - 0.5
    axes.vlines(edges, -0.5, window - 0.5, colors='0.8', linewidth=0.3)
    axes.hlines(edges, -0.5, window - 0.5, colors='0.8', linewidth=0.3)
    axes.set_xlabel(f"{who}'s window: column", fontsize=8)
    axes.set_ylabel('row', fontsize=8)
    values = np.asarray(observation, np.float64)
    for slot in range(FOODS):
        row, col, level = values[3 * slot : 3 * slot + 3]
        if level > 0:
            axes.add_patch(Rectangle((col - 0.4, row - 0.4), 0.8, 0.8, color='tab:green', alpha=0.7))
            axes.annotate(f'{level:.0f}', (col, row), ha='center', va='center', fontsize=8, color='white')
    for start, dot, label in ((3 * FOODS, colour, who), (3 * FOODS + 3, other_colour, 'other')):
        row, col, level = values[start : start + 3]
        if level > 0:
            axes.add_patch(Circle((col, row), 0.35, color=dot))
            axes.annotate(f'{level:.0f}', (col, row), ha='center', va='center', fontsize=8, color='white')
            axes.annotate(label, (col, row + 0.55), ha='center', va='top', fontsize=6, color=dot)


def _draw_foraging(
    panels: Sequence[Axes], steps: BagSteps, index: int, sight: int = SIGHT, relative: bool = False
) -> None:
    """The controlled agent's view window; the opponent's beside it when its view was recorded."""
    action = FORAGING_ACTIONS[int(steps.action[index, 0])]
    window = min(2 * sight + 1, FIELD_SIZE)

    def in_window(observation: NDArray[np.float32]) -> NDArray[np.float32]:
        return window_from_relative(observation) if relative else observation

    _window(panels[0], in_window(steps.observation[index]), 'agent', AGENT_COLOUR, OPPONENT_COLOUR, window)
    _title(panels[0], steps, index, f'action {action}')
    if len(panels) > 1 and steps.has_opponent[index]:
        seen = in_window(steps.opponent_observation[index])
        _window(panels[1], seen, 'opponent', OPPONENT_COLOUR, AGENT_COLOUR, window)
        panels[1].set_title(
            f"opponent's view\naction {FORAGING_ACTIONS[int(steps.opponent_action[index, 0])]}", fontsize=9
        )


def _one_panel(steps: BagSteps) -> int:
    return 1


def _foraging_panels(steps: BagSteps) -> int:
    return 2 if steps.has_opponent.any() else 1


SPEAKER_LISTENER = Scene('speaker_listener', 13, _one_panel, _draw_speaker_listener)
DOUBLE_SPEAKER_LISTENER = Scene('double_speaker_listener', 18, _one_panel, _draw_double_speaker_listener)
FORAGING = Scene('level_based_foraging', 18, _foraging_panels, _draw_foraging)
FORAGING_FULL_SIGHT = Scene(
    'level_based_foraging_full_sight',
    18,
    _foraging_panels,
    functools.partial(_draw_foraging, sight=FIELD_SIZE, relative=True),
)

SCENES = {
    'speaker_listener': SPEAKER_LISTENER,
    'speaker_listener_euclidean': SPEAKER_LISTENER,
    'speaker_listener_mpe': SPEAKER_LISTENER,
    'double_speaker_listener': DOUBLE_SPEAKER_LISTENER,
    'double_speaker_listener_euclidean': DOUBLE_SPEAKER_LISTENER,
    'double_speaker_listener_mpe': DOUBLE_SPEAKER_LISTENER,
    'level_based_foraging': FORAGING,
    'level_based_foraging_full_sight': FORAGING_FULL_SIGHT,
}
"""Environment name (as env nodes announce it) -> its scene."""


def scene_for(environment: str, observation_width: int) -> Scene:
    """The scene of ``environment``, checked against the recorded observations' width.

    Raises:
        ValueError: No scene draws ``environment``, or its observations are not the scene's width.
    """
    scene = SCENES.get(environment)
    if scene is None:
        msg = f'no scene draws {environment!r}; liom render draws {", ".join(SCENES)}'
        raise ValueError(msg)
    if observation_width != scene.observation_width:
        msg = (
            f'the recorded observations have {observation_width} values, '
            f'a {environment} observation has {scene.observation_width}'
        )
        raise ValueError(msg)
    return scene
