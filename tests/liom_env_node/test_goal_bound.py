"""Tests of the listener's return ceiling: the search, its physics and its command."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from liom_env_node import goal_bound
from liom_env_node.arena import Arena
from liom_env_node.environments import builtin_environment
from liom_env_node.goal_bound import best_plans, format_bounds, listener_bounds, speaker_listener_starts
from liom_env_node.particles import HORIZON, INTEGRATIONS, MOVEMENTS, goal_cost, integrate, movement_force
from liom_env_node.speaker_listener_batched import BatchedSpeakerListener


@pytest.mark.parametrize(
    ('order', 'position_after', 'velocity_after'),
    [('mpe2', [0.0, 0.0], [0.5, 0.0]), ('mpe', [0.05, 0.0], [0.5, 0.0])],
)
def test_integration_orders(order, position_after, velocity_after):
    position, velocity = np.zeros(2), np.zeros(2)
    integrate(position, velocity, movement_force(np.array(2)), order)  # right, from rest
    np.testing.assert_allclose(position, position_after)
    np.testing.assert_allclose(velocity, velocity_after)
    integrate(position, velocity, np.zeros(2), order)  # coast: damped by a quarter
    moved = 0.05 if order == 'mpe2' else 0.05 + 0.0375
    np.testing.assert_allclose(position, [moved, 0.0])
    np.testing.assert_allclose(velocity, [0.375, 0.0])


def test_an_unknown_integration_order_is_refused():
    with pytest.raises(ValueError, match="unknown integration order 'euler'"):
        integrate(np.zeros(2), np.zeros(2), np.zeros(2), 'euler')


@pytest.mark.parametrize('cost', ['squared', 'euclidean'])
def test_a_plan_replayed_in_the_environment_earns_the_return_it_promised(cost):
    env = BatchedSpeakerListener(40, seed=3, cost=cost)
    env.reset()
    state = env.get_state()
    rows = np.arange(env.copies)
    start = state.agent_position[:, 1] - state.landmark_position[rows, state.goal[:, 1]]
    plan = best_plans(start, np.zeros_like(start), HORIZON, 'mpe2', cost, beam=4)
    assert plan.actions.shape == (env.copies, HORIZON)
    for t in range(HORIZON):
        step = env.step(plan.actions[:, t : t + 1], np.zeros((env.copies, 1), np.int64))
    assert step.truncated.all()
    np.testing.assert_allclose(step.episode_return, plan.returns, rtol=1e-5)


def _return_of(actions, offset, order):
    position, velocity, total = offset.copy(), np.zeros(2), 0.0
    for move in actions:
        integrate(position, velocity, movement_force(np.array(move)), order)
        total -= float(goal_cost(position, 'squared'))
    return total


@pytest.mark.parametrize('order', INTEGRATIONS)
def test_the_search_beats_every_sampled_sequence_and_its_own_plan_scores_as_claimed(order):
    rng = np.random.default_rng(0)
    offsets = rng.uniform(-2.0, 2.0, size=(6, 2))
    plan = best_plans(offsets, np.zeros_like(offsets), 12, order, beam=16)
    for offset, best, actions in zip(offsets, plan.returns, plan.actions, strict=True):
        assert _return_of(actions, offset, order) == pytest.approx(best, rel=1e-12)
        sampled = max(_return_of(rng.integers(len(MOVEMENTS), size=12), offset, order) for _ in range(300))
        assert best >= sampled
        assert best >= _return_of(np.zeros(12, np.int64), offset, order)


def test_at_rest_on_the_goal_the_best_is_to_stay():
    plan = best_plans(np.zeros((2, 2)), np.zeros((2, 2)), 5)
    np.testing.assert_array_equal(plan.returns, [0.0, 0.0])
    np.testing.assert_array_equal(plan.actions, np.zeros((2, 5), np.int64))


@pytest.mark.parametrize(
    ('arguments', 'match'),
    [
        ({'integration': 'verlet'}, "unknown integration order 'verlet'"),
        ({'cost': 'manhattan'}, "unknown goal cost 'manhattan'"),
        ({'beam': 0}, r'beam \(0\) and steps \(3\) must be positive'),
    ],
)
def test_bad_search_settings_are_named(arguments, match):
    with pytest.raises(ValueError, match=match):
        best_plans(np.zeros((1, 2)), np.zeros((1, 2)), 3, **arguments)


def test_mismatched_arrays_are_named():
    with pytest.raises(ValueError, match=r'offset \(3, 2\) and velocity \(2, 2\)'):
        best_plans(np.zeros((3, 2)), np.zeros((2, 2)), 3)


def test_knowing_the_goal_earlier_and_moving_with_the_new_velocity_both_raise_the_ceiling():
    bounds = {order: listener_bounds(150, seed=1, integration=order, beam=4) for order in INTEGRATIONS}
    for bound in bounds.values():
        assert bound.informed.shape == bound.after_first_move.shape == (150,)
        assert bound.after_first_move.mean() < bound.informed.mean()
    # The original order moves the listener in the step its action is taken: a step earlier.
    assert bounds['mpe'].informed.mean() > bounds['mpe2'].informed.mean() + 0.5
    table = format_bounds(list(bounds.values()))
    assert table.count('\n') == 3
    assert '| mpe | squared |' in table


def test_the_bound_plays_the_states_an_arena_of_as_many_copies_plays_after_a_reset():
    spec = builtin_environment('speaker_listener')
    assert spec.make_batched is not None
    env = spec.make_batched(30, 7)
    assert isinstance(env, BatchedSpeakerListener)
    Arena(env, spec.make_opponents(), None, 7).reset(7)
    starts = speaker_listener_starts(30, 7)
    np.testing.assert_array_equal(starts.agent_position, env.get_state().agent_position)
    np.testing.assert_array_equal(starts.goal, env.get_state().goal)
    assert not np.array_equal(starts.agent_position, speaker_listener_starts(30, 8).agent_position)


def _command(argv):
    parser = argparse.ArgumentParser(prog='liom')
    goal_bound.add_parser(parser.add_subparsers(dest='command', required=True))
    arguments = parser.parse_args(argv)
    return arguments.run(arguments)


def test_the_command_prints_one_row_per_integration_order(capsys):
    assert _command(['bound', '--episodes', '20', '--beam', '2', '--seed', '4']) == 0
    out = capsys.readouterr().out
    assert out.startswith('# speaker-listener, 20 initial states (seed 4), 25 steps, beam 2')
    assert '| mpe2 | squared |' in out
    assert '| mpe | squared |' in out


def test_the_command_refuses_a_single_episode():
    with pytest.raises(ValueError, match='--episodes must be at least 2'):
        _command(['bound', '--episodes', '1'])
