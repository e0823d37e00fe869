"""Tests of liom_trainer.scenes: what a frame shows is where the recorded observations put it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from tests.bag_files import records, rollout_batches, write_bag

from liom_env_node.foraging import window_from_relative
from liom_trainer.bag_steps import BagSteps, read_bag_steps
from liom_trainer.scenes import AGENT_COLOUR, OPPONENT_COLOUR, SCENES, scene_for


def first_episode(tmp_path, environment: str, steps: int) -> BagSteps:
    bag = write_bag(tmp_path / environment, records(rollout_batches(environment, 1, steps, seed=5)))
    rows = read_bag_steps(bag)
    return rows.select(rows.episode == 0)


def draw(steps: BagSteps, environment: str, index: int) -> list[Axes]:
    scene = SCENES[environment]
    figure = Figure()
    axes = list(figure.subplots(1, scene.panels(steps), squeeze=False)[0])
    scene.draw(axes, steps, index)
    return axes


def marker(axes, colour: str) -> np.ndarray:
    """Where the agent of ``colour`` stands (its round marker)."""
    (line,) = [line for line in axes.lines if line.get_marker() == 'o' and line.get_color() == colour]
    return np.array([line.get_xdata()[0], line.get_ydata()[0]])


def circles(axes, radius: float) -> list[Circle]:
    return [p for p in axes.patches if isinstance(p, Circle) and p.get_radius() == radius]


@pytest.mark.parametrize('index', [0, 7, 24])
def test_speaker_listener_puts_landmarks_listener_and_goal_where_the_observations_say(tmp_path, index):
    steps = first_episode(tmp_path, 'speaker_listener', 26)
    (axes,) = draw(steps, 'speaker_listener', index)
    listener = marker(axes, AGENT_COLOUR)
    landmarks = np.array([c.center for c in circles(axes, 0.06)])
    np.testing.assert_allclose(landmarks - listener, steps.observation[index, 2:8].reshape(3, 2), atol=1e-6)
    np.testing.assert_allclose(landmarks.mean(axis=0), 0.0, atol=1e-6)  # the landmarks' frame
    (goal,) = circles(axes, 0.13)
    np.testing.assert_allclose(goal.center, landmarks[int(steps.opponent_observation[index].argmax())])
    trail = next(line for line in axes.lines if line.get_marker() == 'None')
    assert np.asarray(trail.get_xdata()).shape == (index + 1,)
    assert f't = {index}' in axes.get_title()


def test_double_speaker_listener_puts_the_opponent_where_the_agent_sees_it(tmp_path):
    steps = first_episode(tmp_path, 'double_speaker_listener', 26)
    index = 12
    (axes,) = draw(steps, 'double_speaker_listener', index)
    agent, opponent = marker(axes, AGENT_COLOUR), marker(axes, OPPONENT_COLOUR)
    np.testing.assert_allclose(opponent - agent, steps.observation[index, 8:10], atol=1e-6)
    landmarks = np.array([c.center for c in circles(axes, 0.06)])
    goals = {tuple(c.center): c.get_edgecolor() for c in circles(axes, 0.13)}
    assert tuple(landmarks[int(steps.observation[index, 10:13].argmax())]) in goals  # the opponent's goal
    assert tuple(landmarks[int(steps.opponent_observation[index, 8:11].argmax())]) in goals  # the agent's
    assert f'says m{steps.action[index, 1]}' in axes.get_title()


@pytest.mark.parametrize(
    ('environment', 'in_window', 'window'),
    [
        ('level_based_foraging', lambda observation: observation, 9),
        ('level_based_foraging_full_sight', window_from_relative, 20),
    ],
)
def test_foraging_shows_each_visible_food_and_both_windows(tmp_path, environment, in_window, window):
    steps = first_episode(tmp_path, environment, 50)
    shown = 0
    for index in range(len(steps)):
        agent_view, opponent_view = draw(steps, environment, index)
        for axes, observation in (
            (agent_view, in_window(steps.observation[index])),
            (opponent_view, in_window(steps.opponent_observation[index])),
        ):
            assert axes.get_xlim() == (-0.5, window - 0.5)
            foods = observation[:12].reshape(4, 3)
            visible = foods[foods[:, 2] > 0]
            drawn = sorted(
                (r.get_x() + 0.4, r.get_y() + 0.4) for r in axes.patches if isinstance(r, Rectangle)
            )
            np.testing.assert_allclose(drawn, sorted((col, row) for row, col, _ in visible), atol=1e-6)
            shown += len(visible)
            own = next(p for p in axes.patches if isinstance(p, Circle))
            np.testing.assert_allclose(own.center, (observation[13], observation[12]))
    assert shown > 0, 'no food was ever in sight'


def test_foraging_without_the_opponent_has_one_panel(tmp_path):
    steps = first_episode(tmp_path, 'level_based_foraging', 10)
    local = dataclasses.replace(steps, has_opponent=np.zeros(len(steps), np.bool_))
    assert SCENES['level_based_foraging'].panels(local) == 1
    assert SCENES['level_based_foraging'].panels(steps) == 2


@pytest.mark.parametrize(
    ('environment', 'width', 'error'),
    [
        ('signal_game', 4, "no scene draws 'signal_game'; liom render draws speaker_listener"),
        (
            'level_based_foraging',
            13,
            'the recorded observations have 13 values, a level_based_foraging observation has 18',
        ),
    ],
)
def test_an_environment_no_scene_draws_is_named(environment, width, error):
    with pytest.raises(ValueError, match=error):
        scene_for(environment, width)
