import dataclasses

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, parallel_seed_test

from liom_env_node.foraging import (
    FULL_SIGHT,
    MAX_EPISODE_STEPS,
    SIGHT,
    ForagingState,
    LevelBasedForaging,
    relative_to_self,
    window_from_relative,
)
from liom_env_node.foraging_batched import BatchedLevelBasedForaging
from liom_env_node.foraging_heuristics import ForagingHeuristics

AGENTS = ('agent_0', 'agent_1')
NONE, NORTH, SOUTH, WEST, EAST, LOAD = range(6)


def make_state(players, foods, step=0, spawned=None):
    """A one-copy state from (row, col, level) triples of the two players and the foods."""
    food_position = np.full((1, 4, 2), -1)
    food_level = np.zeros((1, 4), dtype=np.int64)
    for slot, (row, col, level) in enumerate(foods):
        food_position[0, slot] = (row, col)
        food_level[0, slot] = level
    return ForagingState(
        player_position=np.array([[p[:2] for p in players]]),
        player_level=np.array([[p[2] for p in players]]),
        food_position=food_position,
        food_level=food_level,
        food_spawned=np.array([sum(f[2] for f in foods) if spawned is None else spawned]),
        step=np.array([step]),
    )


def assert_states_equal(a, b, rows=None):
    for field in dataclasses.fields(ForagingState):
        if field.name == 'game_over':
            continue
        left, right = getattr(a, field.name), getattr(b, field.name)
        if rows is not None:
            left = left[rows]
        np.testing.assert_array_equal(left, right, err_msg=field.name)


def reference_observations(env):
    observations = env.observations()
    return np.stack([observations[agent] for agent in AGENTS])


def reference_at(state):
    env = LevelBasedForaging()
    env.set_state(state)
    return env


def batched_at(state):
    env = BatchedLevelBasedForaging(state.copies, seed=0)
    env.set_state(state)
    return env


def step_both(reference, batched, actions):
    """Step a one-copy reference and batched pair with the same (agent_0, agent_1) actions."""
    outcome = reference.step(dict(zip(AGENTS, actions, strict=True)))
    result = batched.step(np.array([[actions[0]]]), np.array([[actions[1]]]))
    observation, reward, terminated, truncated, _ = outcome
    np.testing.assert_array_equal(result.final_observation[0], observation['agent_0'])
    np.testing.assert_array_equal(result.final_opponent_observation[0], observation['agent_1'])
    np.testing.assert_allclose(
        [result.reward[0], result.opponent_reward[0]], [reward['agent_0'], reward['agent_1']], atol=1e-6
    )
    assert (bool(result.terminated[0]), bool(result.truncated[0])) == (
        terminated['agent_0'],
        truncated['agent_0'],
    )
    return outcome, result


# --- reference: PettingZoo API -------------------------------------------------------------------


def test_reference_passes_pettingzoo_parallel_api_test():
    parallel_api_test(LevelBasedForaging(), num_cycles=1000)


def test_reference_passes_pettingzoo_seed_test():
    parallel_seed_test(LevelBasedForaging)


def test_agents_spaces_and_metadata():
    env = LevelBasedForaging()
    assert env.possible_agents == list(AGENTS)
    assert (env.controlled_agent, env.opponent_agent) == ('agent_0', 'agent_1')
    assert (BatchedLevelBasedForaging.controlled_agent, BatchedLevelBasedForaging.opponent_agent) == AGENTS
    assert env.metadata == {'name': 'level_based_foraging_v0', 'render_modes': [], 'is_parallelizable': True}
    for agent in AGENTS:
        box = env.observation_space(agent)
        assert isinstance(box, spaces.Box)
        assert box.shape == (18,)
        assert box.dtype == np.dtype(np.float32)
        assert env.action_space(agent) == spaces.Discrete(6)
    batched = BatchedLevelBasedForaging(3, seed=0)
    assert batched.spaces.controlled_observation_dim == batched.spaces.opponent_observation_dim == 18
    assert batched.spaces.controlled_action_sizes == batched.spaces.opponent_action_sizes == (6,)


def test_reset_with_same_seed_gives_same_episode_and_other_seeds_differ():
    a, b = LevelBasedForaging(), LevelBasedForaging()
    a.reset(seed=7)
    b.reset(seed=7)
    assert_states_equal(a.get_state(), b.get_state())
    b.reset(seed=8)
    assert not np.array_equal(a.get_state().player_position, b.get_state().player_position)


def test_reference_state_round_trip_keeps_observations():
    source = LevelBasedForaging()
    observations, _ = source.reset(seed=3)
    for _ in range(5):
        observations, *_ = source.step({'agent_0': LOAD, 'agent_1': EAST})
    target = LevelBasedForaging()
    target.set_state(source.get_state())
    assert_states_equal(target.get_state(), source.get_state())
    assert target.agents == list(AGENTS)
    np.testing.assert_array_equal(reference_observations(target), np.stack([observations[a] for a in AGENTS]))


# --- rules, checked on both implementations --------------------------------------------------------


def test_time_limit_truncates_and_empties_agents():
    state = make_state([(5, 5, 1), (10, 10, 2)], [(2, 2, 3)], step=MAX_EPISODE_STEPS - 1)
    reference, batched = reference_at(state), batched_at(state)
    (_, reward, terminated, truncated, _), _ = step_both(reference, batched, (NONE, NONE))
    assert truncated == dict.fromkeys(AGENTS, True)
    assert terminated == dict.fromkeys(AGENTS, False)
    assert reward == dict.fromkeys(AGENTS, 0.0)
    assert reference.agents == []


def test_joint_load_collects_and_splits_reward_by_level():
    # Level 3 food between a level-1 and a level-2 player: only together can they load it.
    state = make_state([(4, 5, 1), (4, 7, 2)], [(4, 6, 3), (12, 12, 1)], spawned=4)
    reference, batched = reference_at(state), batched_at(state)
    (_, reward, terminated, _, _), _ = step_both(reference, batched, (LOAD, NONE))
    assert reward == dict.fromkeys(AGENTS, 0.0)
    (_, reward, terminated, _, _), _ = step_both(reference, batched, (LOAD, LOAD))
    assert reward['agent_0'] == pytest.approx(1 * 3 / (3 * 4))
    assert reward['agent_1'] == pytest.approx(2 * 3 / (3 * 4))
    assert not terminated['agent_0']
    assert_states_equal(batched.get_state(), reference.get_state())
    assert batched.get_state().food_level.tolist() == [[1, 0, 0, 0]]


def test_collecting_the_last_food_terminates_even_on_the_last_step():
    state = make_state([(4, 5, 2), (15, 15, 1)], [(4, 6, 2)], step=MAX_EPISODE_STEPS - 1, spawned=5)
    reference, batched = reference_at(state), batched_at(state)
    (_, reward, terminated, truncated, _), _ = step_both(reference, batched, (LOAD, NONE))
    assert terminated == dict.fromkeys(AGENTS, True)
    assert truncated == dict.fromkeys(AGENTS, False)
    assert reward['agent_0'] == pytest.approx(2 / 5)
    assert reference.agents == []


@pytest.mark.parametrize(
    ('players', 'actions', 'positions'),
    [
        ([(5, 5, 1), (5, 7, 1)], (EAST, WEST), [(5, 5), (5, 7)]),  # both target (5, 6): neither moves
        ([(5, 5, 1), (5, 6, 1)], (EAST, NONE), [(5, 5), (5, 6)]),  # into a standing player
        ([(5, 5, 1), (5, 6, 1)], (EAST, WEST), [(5, 6), (5, 5)]),  # swap
        ([(5, 5, 1), (5, 6, 1)], (EAST, EAST), [(5, 6), (5, 7)]),  # follow
        ([(0, 0, 1), (19, 19, 1)], (NORTH, SOUTH), [(0, 0), (19, 19)]),  # walls: NONE
        ([(9, 9, 1), (15, 5, 1)], (SOUTH, LOAD), [(9, 9), (15, 5)]),  # onto food / LOAD without food
    ],
)
def test_moves_collisions_and_invalid_moves_agree(players, actions, positions):
    state = make_state(players, [(10, 9, 2), (3, 15, 1)])
    reference, batched = reference_at(state), batched_at(state)
    step_both(reference, batched, actions)
    assert reference.get_state().player_position[0].tolist() == [list(p) for p in positions]
    assert_states_equal(batched.get_state(), reference.get_state())


def test_other_player_visible_beyond_the_food_window_near_the_edge():
    # agent_0 at row 2 has window rows 0..6 for food, yet sees agent_1 at row 8 (window row 8).
    state = make_state([(2, 10, 1), (8, 10, 2)], [(8, 12, 1), (15, 3, 2)])
    reference, batched = reference_at(state), batched_at(state)
    expected = reference_observations(reference)
    observation = batched.reset_copies(np.zeros(1, dtype=np.bool_))
    np.testing.assert_array_equal(observation.observation[0], expected[0])
    np.testing.assert_array_equal(observation.opponent_observation[0], expected[1])
    assert expected[0, 0:3].tolist() == [-1, -1, 0]  # the food at row 8 is out of agent_0's window
    assert expected[0, 12:18].tolist() == [2, 4, 1, 8, 4, 2]
    assert expected[1, 15:18].tolist() == [-1, -1, 0]  # agent_1 (origin row 4) does not see row 2


# --- bad actions ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('action', 'pattern'),
    [
        (6, r'agent_1: action 6 is outside the action space Discrete\(6\)'),
        (-1, r'agent_1: action -1 is outside the action space Discrete\(6\)'),
        (np.int64(7), r'agent_1: action np\.int64\(7\) is outside the action space Discrete\(6\)'),
        (np.array([1, 2]), r'agent_1: action array\(\[1, 2\]\) is outside the action space Discrete\(6\)'),
        (2.0, r'agent_1: action 2\.0 is outside the action space Discrete\(6\)'),
    ],
)
def test_reference_rejects_actions_outside_the_space(action, pattern):
    env = LevelBasedForaging()
    env.reset(seed=0)
    before = env.get_state()
    with pytest.raises(ValueError, match=pattern):
        env.step({'agent_0': NONE, 'agent_1': action})
    assert_states_equal(env.get_state(), before)  # nothing was stepped


def test_reference_rejects_missing_and_unknown_agents():
    env = LevelBasedForaging()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r'agent_1: no action given'):
        env.step({'agent_0': NONE})
    with pytest.raises(ValueError, match=r'agent_2: not an agent'):
        env.step({'agent_0': NONE, 'agent_1': NONE, 'agent_2': NONE})


def test_reference_refuses_to_step_a_finished_episode():
    env = reference_at(make_state([(5, 5, 1), (10, 10, 2)], [(2, 2, 3)], step=MAX_EPISODE_STEPS - 1))
    env.step({'agent_0': NONE, 'agent_1': NONE})
    with pytest.raises(RuntimeError, match='reset'):
        env.step({'agent_0': NONE, 'agent_1': NONE})


def batched_one(sight, relative=False):
    return BatchedLevelBasedForaging(1, seed=0, sight=sight, relative=relative)


@pytest.mark.parametrize('make', [LevelBasedForaging, batched_one])
def test_full_sight_shows_the_whole_field_in_field_coordinates(make):
    state = make_state([(2, 3, 1), (17, 18, 2)], [(10, 1, 2), (16, 16, 1)])
    seen = {}
    for sight in (SIGHT, FULL_SIGHT):
        env = make(sight=sight)
        env.set_state(state)
        if isinstance(env, LevelBasedForaging):
            seen[sight] = reference_observations(env)
        else:
            first = env.reset_copies(np.zeros(1, dtype=np.bool_))
            seen[sight] = np.stack([first.observation[0], first.opponent_observation[0]])
    # Sight 4: agent_0 sees no food and not the other player; agent_1 sees the food at (16, 16).
    np.testing.assert_array_equal(seen[SIGHT][0], [-1, -1, 0] * 4 + [2, 3, 1, -1, -1, 0])
    np.testing.assert_array_equal(seen[SIGHT][1][:3], [3, 2, 1])
    np.testing.assert_array_equal(
        seen[FULL_SIGHT],
        [
            [10, 1, 2, 16, 16, 1, *[-1, -1, 0] * 2, 2, 3, 1, 17, 18, 2],
            [10, 1, 2, 16, 16, 1, *[-1, -1, 0] * 2, 17, 18, 2, 2, 3, 1],
        ],
    )


@pytest.mark.parametrize('make', [LevelBasedForaging, batched_one])
def test_relative_observations_give_offsets_from_the_observer(make):
    state = make_state([(2, 3, 1), (17, 18, 2)], [(10, 1, 2), (16, 16, 1)])
    env = make(sight=SIGHT, relative=True) if make is batched_one else make(relative=True)
    env.set_state(state)
    if isinstance(env, LevelBasedForaging):
        seen = reference_observations(env)
        assert all(env.observation_space(agent).contains(seen[k]) for k, agent in enumerate(AGENTS))
    else:
        first = env.reset_copies(np.zeros(1, dtype=np.bool_))
        seen = np.stack([first.observation[0], first.opponent_observation[0]])
    # Sight 4: agent_1 at window (4, 4) sees the food at window (3, 2): offset (-1, -2).
    np.testing.assert_array_equal(seen[0], [-1, -1, 0] * 4 + [2, 3, 1, -1, -1, 0])
    np.testing.assert_array_equal(seen[1], [-1, -2, 1, *[-1, -1, 0] * 3, 4, 4, 2, -1, -1, 0])


def test_the_relative_view_round_trips_and_the_heuristics_act_alike_on_it():
    observations = BatchedLevelBasedForaging(400, seed=2, sight=FULL_SIGHT).reset(2).observation
    relative = relative_to_self(observations)
    assert (relative != observations).any()
    np.testing.assert_array_equal(window_from_relative(relative), observations)
    plain, shifted = ForagingHeuristics(), ForagingHeuristics(relative=True)
    for rule in range(4):
        variant = np.full(400, rule)
        state = plain.initial_state(400)
        want, _ = plain.act_as(variant, observations, state, np.random.default_rng(rule))
        got, _ = shifted.act_as(variant, relative, state, np.random.default_rng(rule))
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize('sight', [0, 21, 2.0, True, '4'])
@pytest.mark.parametrize('make', [LevelBasedForaging, batched_one])
def test_a_sight_outside_the_field_is_refused(make, sight):
    with pytest.raises(ValueError, match=r'sight must be a whole number of cells in 1\.\.20'):
        make(sight=sight)


@pytest.mark.parametrize(
    ('controlled', 'opponent', 'pattern'),
    [
        ([[6], [0]], [[0], [0]], r'agent_0: action 6 \(copy 0\) is outside the action space Discrete\(6\)'),
        ([[0], [0]], [[0], [-1]], r'agent_1: action -1 \(copy 1\) is outside the action space Discrete\(6\)'),
        ([0, 0], [[0], [0]], r'agent_0: actions of shape \(2,\) do not fit Discrete\(6\) for 2 copies'),
        (
            [[0], [0]],
            [[1.0], [2.0]],
            r'agent_1: actions must be integers for Discrete\(6\), got dtype float64',
        ),
    ],
)
def test_batched_rejects_actions_outside_the_space(controlled, opponent, pattern):
    env = BatchedLevelBasedForaging(2, seed=0)
    before = env.get_state()
    with pytest.raises(ValueError, match=pattern):
        env.step(np.array(controlled), np.array(opponent))
    assert_states_equal(env.get_state(), before)


def test_batched_set_state_rejects_mismatches():
    env = BatchedLevelBasedForaging(2, seed=0)
    with pytest.raises(ValueError, match='state of 1 copies does not fit 2 copies'):
        env.set_state(env.get_state().select(0))
    over = dataclasses.replace(env.get_state(), game_over=np.array([False, True]))
    with pytest.raises(ValueError, match='copy 1 of the state is game over'):
        env.set_state(over)
    with pytest.raises(ValueError, match=r'ForagingState\.food_level has shape \(2, 3\)'):
        dataclasses.replace(env.get_state(), food_level=np.ones((2, 3), dtype=np.int64))


# --- batched against reference -------------------------------------------------------------------

EPISODES = 320
"""Episodes run side by side: groups of uniform random, LOAD-biased random, heuristic pairs from a
fresh state, and heuristic pairs from a state with one food left (so that some episodes terminate)."""


def _joint_actions(rng, group, heuristic, observations, relative):
    """Actions (episodes, 2) of every episode's two agents, from the reference observations."""
    actions = rng.integers(0, 6, size=(EPISODES, 2))
    biased = group == 1
    actions[biased] = np.where(rng.random((int(biased.sum()), 2)) < 0.5, LOAD, actions[biased])
    family = ForagingHeuristics(relative=relative)
    for k, policy in enumerate(family.member(v) for v in range(4)):
        rows = np.flatnonzero((group >= 2) & (heuristic == k))
        for agent in range(2):
            chosen, _ = policy.act(observations[rows, agent], np.zeros((rows.size, 0), np.float32), rng)
            actions[rows, agent] = chosen[:, 0]
    return actions


@pytest.mark.parametrize(
    ('sight', 'relative'), [(SIGHT, False), (7, False), (FULL_SIGHT, False), (FULL_SIGHT, True)]
)
def test_batched_reproduces_reference_step_by_step(sight, relative):
    group = np.arange(EPISODES) % 4
    heuristic = (np.arange(EPISODES) // 4) % 4
    references = [LevelBasedForaging(sight=sight, relative=relative) for _ in range(EPISODES)]
    states = []
    for seed, reference in enumerate(references):
        reference.reset(seed=1000 + seed)
        state = reference.get_state()
        if group[seed] == 3:
            level = state.food_level.copy()
            level[:, 1:] = 0
            state = dataclasses.replace(state, food_level=level)
            reference.set_state(state)
        states.append(state)
    batched = BatchedLevelBasedForaging(EPISODES, seed=0, sight=sight, relative=relative)
    batched.set_state(ForagingState.concatenate(states))
    observations = np.stack([reference_observations(reference) for reference in references])
    first = batched.reset_copies(np.zeros(EPISODES, dtype=np.bool_))
    np.testing.assert_array_equal(first.observation, observations[:, 0])
    np.testing.assert_array_equal(first.opponent_observation, observations[:, 1])

    rng = np.random.default_rng(0)
    live = np.ones(EPISODES, dtype=np.bool_)
    collected = np.zeros(EPISODES, dtype=np.bool_)
    terminated = np.zeros(EPISODES, dtype=np.bool_)
    truncated = np.zeros(EPISODES, dtype=np.bool_)
    collisions = joint_loads = 0
    for step in range(MAX_EPISODE_STEPS):
        actions = _joint_actions(rng, group, heuristic, observations, relative)
        result = batched.step(actions[:, :1], actions[:, 1:])
        rows = np.flatnonzero(live)
        rewards = np.zeros((EPISODES, 2))
        ends = np.zeros((EPISODES, 2), dtype=np.bool_)
        for i in rows:
            simulation = references[i]._env  # lbforaging's own judgement of which moves were valid
            before = [player.position for player in simulation.players]
            valid = [
                NORTH <= actions[i, j] <= EAST
                and any(a.value == actions[i, j] for a in simulation._valid_actions[p])
                for j, p in enumerate(simulation.players)
            ]
            observation, reward, term, trunc, _ = references[i].step(
                dict(zip(AGENTS, actions[i], strict=True))
            )
            collisions += sum(
                v and p.position == b for v, p, b in zip(valid, simulation.players, before, strict=True)
            )
            observations[i] = np.stack([observation[agent] for agent in AGENTS])
            rewards[i] = (reward['agent_0'], reward['agent_1'])
            ends[i] = (term['agent_0'], trunc['agent_0'])
        message = f'step {step + 1}'
        np.testing.assert_array_equal(result.final_observation[rows], observations[rows, 0], err_msg=message)
        np.testing.assert_array_equal(
            result.final_opponent_observation[rows], observations[rows, 1], err_msg=message
        )
        np.testing.assert_allclose(result.reward[rows], rewards[rows, 0], atol=1e-6, err_msg=message)
        np.testing.assert_allclose(result.opponent_reward[rows], rewards[rows, 1], atol=1e-6, err_msg=message)
        np.testing.assert_array_equal(result.terminated[rows], ends[rows, 0], err_msg=message)
        np.testing.assert_array_equal(result.truncated[rows], ends[rows, 1], err_msg=message)
        running = rows[~result.done[rows]]
        if running.size:
            reference_state = ForagingState.concatenate([references[i].get_state() for i in running])
            assert_states_equal(batched.get_state(), reference_state, rows=running)
        collected[rows] |= rewards[rows].max(axis=1) > 0
        joint_loads += int((rewards[rows].min(axis=1) > 0).sum())
        terminated[rows] = ends[rows, 0]
        truncated[rows] = ends[rows, 1]
        live[rows] = ~result.done[rows]
        # A finished copy restarted with a fresh episode; keep its policies fed with its own view.
        observations[~live, 0] = result.observation[~live]
        observations[~live, 1] = result.opponent_observation[~live]
        if not live.any():
            break
    assert not live.any()
    # The comparison must not pass vacuously: food was collected, both endings and collisions occurred.
    assert collected.sum() >= 60, collected.sum()
    assert terminated.sum() >= 10, terminated.sum()
    assert truncated.sum() >= 100, truncated.sum()
    assert (terminated | truncated).all()
    assert not (terminated & truncated).any()
    assert collisions >= 50
    assert joint_loads >= 1


# --- batched resets ------------------------------------------------------------------------------


@pytest.mark.parametrize('seed', [0, 1, 2, 3, 4])
def test_batched_initial_states_satisfy_the_spawn_rules(seed):
    state = BatchedLevelBasedForaging(500, seed=seed).get_state()
    players, foods = state.player_position, state.food_position
    assert ((players >= 0) & (players < 20)).all()
    assert (players[:, 0] != players[:, 1]).any(axis=-1).all()
    assert set(np.unique(state.player_level)) == {1, 2}
    assert (state.food_level >= 1).all()  # all four foods spawn
    team = state.player_level.sum(axis=1, keepdims=True)
    assert (state.food_level <= team).all()
    assert (state.food_level == team).any()
    assert (state.food_level == 1).any()
    assert ((foods >= 1) & (foods <= 18)).all()
    keys = foods[..., 0] * 20 + foods[..., 1]
    assert (np.diff(keys, axis=1) > 0).all()  # sorted by (row, col)
    for a in range(4):
        assert (foods[:, a, None] != players).any(axis=-1).all()  # no food under a player
        for b in range(a + 1, 4):
            d_row, d_col = np.abs(foods[:, a] - foods[:, b]).T
            assert not ((d_row <= 1) & (d_col <= 1)).any()
            assert not ((d_row == 0) & (d_col <= 2)).any()
            assert not ((d_col == 0) & (d_row <= 2)).any()
    np.testing.assert_array_equal(state.food_spawned, state.food_level.sum(axis=1))
    assert (state.step == 0).all()


def test_batched_initial_states_cover_the_field():
    state = BatchedLevelBasedForaging(4000, seed=5).get_state()
    cells = state.player_position[..., 0] * 20 + state.player_position[..., 1]
    assert np.unique(cells).size == 400  # players anywhere, borders included
    foods = state.food_position.reshape(-1, 2)
    assert set(foods[:, 0]) == set(range(1, 19)) == set(foods[:, 1])
    # Player levels are uniform on 1..2: 8000 draws, a 5 sigma band.
    assert abs((state.player_level == 1).mean() - 0.5) < 5 * 0.5 / np.sqrt(8000)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_batched_reset_observations_match_the_reference_on_the_same_state(seed):
    batched = BatchedLevelBasedForaging(40, seed=seed)
    start = batched.reset()
    state = batched.get_state()
    for i in range(state.copies):
        reference = reference_at(state.select(i))
        assert_states_equal(reference.get_state(), state.select(i))  # set_state / get_state both ways
        expected = reference_observations(reference)
        np.testing.assert_array_equal(start.observation[i], expected[0])
        np.testing.assert_array_equal(start.opponent_observation[i], expected[1])


def test_same_seed_gives_same_batched_episodes_and_reseeding_restarts_the_stream():
    a, b = BatchedLevelBasedForaging(8, seed=11), BatchedLevelBasedForaging(8, seed=11)
    assert_states_equal(a.get_state(), b.get_state())
    first = a.reset(seed=5)
    a.reset()
    again = a.reset(seed=5)
    np.testing.assert_array_equal(first.observation, again.observation)
    np.testing.assert_array_equal(b.reset(seed=5).opponent_observation, first.opponent_observation)


def test_auto_reset_restarts_only_finished_copies():
    ending = make_state([(5, 5, 1), (10, 10, 2)], [(2, 2, 3)], step=MAX_EPISODE_STEPS - 1)  # truncates
    clearing = make_state([(4, 5, 2), (15, 15, 1)], [(4, 6, 2)], spawned=5)  # LOAD terminates
    running = make_state([(7, 7, 1), (12, 3, 2)], [(2, 2, 3), (9, 9, 1)], step=10)
    env = batched_at(ForagingState.concatenate([ending, clearing, running]))
    result = env.step(np.array([[NONE], [LOAD], [EAST]]), np.array([[NONE], [NONE], [NONE]]))
    assert result.truncated.tolist() == [True, False, False]
    assert result.terminated.tolist() == [False, True, False]
    state = env.get_state()
    assert state.step.tolist() == [0, 0, 11]
    assert (state.food_level[:2] > 0).all()  # fresh episodes with four foods
    assert state.player_position[2].tolist() == [[7, 8], [12, 3]]  # the running copy went on
    assert state.food_level[2].tolist() == [3, 1, 0, 0]
    # The returned observation is the new episode's; final_observation the one the step produced.
    for i in range(2):
        expected = reference_observations(reference_at(state.select(i)))
        np.testing.assert_array_equal(result.observation[i], expected[0])
        np.testing.assert_array_equal(result.opponent_observation[i], expected[1])
    finished = reference_at(clearing)
    finished.step({'agent_0': LOAD, 'agent_1': NONE})
    np.testing.assert_array_equal(result.final_observation[1], reference_observations(finished)[0])
    assert result.episode_length.tolist() == [1, 1, 0]  # statistics restart when a state is loaded
    np.testing.assert_allclose(result.episode_return, [0.0, 2 / 5, 0.0])


def test_episode_statistics_sum_the_rewards_of_each_episode():
    copies = 16
    env = BatchedLevelBasedForaging(copies, seed=3)
    start = env.reset()
    rng = np.random.default_rng(3)
    policy = ForagingHeuristics().member(3)
    total = np.zeros((copies, 2))
    length = np.zeros(copies, dtype=np.int64)
    observation, opponent_observation = start.observation, start.opponent_observation
    finished = 0
    for _ in range(300):
        empty = np.zeros((copies, 0), np.float32)
        action, _ = policy.act(observation, empty, rng)
        opponent, _ = policy.act(opponent_observation, empty, rng)
        result = env.step(action, opponent)
        total += np.stack([result.reward, result.opponent_reward], axis=1)
        length += 1
        done = result.done
        np.testing.assert_allclose(result.episode_return[done], total[done, 0], atol=1e-5)
        np.testing.assert_allclose(result.opponent_episode_return[done], total[done, 1], atol=1e-5)
        np.testing.assert_array_equal(result.episode_length[done], length[done])
        assert (result.episode_length[done & result.truncated] == MAX_EPISODE_STEPS).all()
        assert (result.episode_return[~done] == 0).all()
        assert (result.episode_length[~done] == 0).all()
        # Clearing the field pays the team exactly 1.
        team = result.episode_return + result.opponent_episode_return
        np.testing.assert_allclose(team[result.terminated], 1.0, atol=1e-9)
        finished += int(done.sum())
        total[done] = 0.0
        length[done] = 0
        observation, opponent_observation = result.observation, result.opponent_observation
    assert finished >= 80


def test_state_select_and_concatenate_round_trip():
    state = BatchedLevelBasedForaging(5, seed=1).get_state()
    parts = [state.select(i) for i in range(5)]
    assert all(part.copies == 1 for part in parts)
    assert_states_equal(ForagingState.concatenate(parts), state)
    assert_states_equal(state.select(np.array([3, 1])), ForagingState.concatenate([parts[3], parts[1]]))
