import numpy as np
import pytest

from liom_env_node.foraging_batched import BatchedLevelBasedForaging
from liom_env_node.foraging_heuristics import HEURISTIC_RULES, ForagingHeuristics, heuristic_opponents
from liom_env_node.opponents import FamilyMember, OpponentPolicy, OpponentSet

FAMILY = ForagingHeuristics()
H1, H2, H3, H4 = (FAMILY.member(k) for k in range(4))

NONE, NORTH, SOUTH, WEST, EAST, LOAD = range(6)
RANDOM = -1
"""Expected action of a case where the heuristic has to fall back to a random action."""


def observation(foods=(), me=(4, 4, 1), other=None):
    """An 18-dim observation from (row, col, level) triples in window coordinates."""
    values = np.array([-1, -1, 0] * 4 + [0, 0, 0, -1, -1, 0], dtype=np.float32)
    for slot, food in enumerate(foods):
        values[3 * slot : 3 * slot + 3] = food
    values[12:15] = me
    if other is not None:
        values[15:18] = other
    return values


def act(policy, observations, seed=0):
    observations = np.atleast_2d(np.asarray(observations, dtype=np.float32))
    state = policy.initial_state(observations.shape[0])
    actions, next_state = policy.act(observations, state, np.random.default_rng(seed))
    assert actions.dtype == np.int64
    assert actions.shape == (observations.shape[0], 1)
    assert next_state.shape == (observations.shape[0], 0)
    return actions[:, 0]


# Two foods that the closest-to-itself rule and the closest-to-centre rule tell apart: seen from
# (4, 4), (2, 3) is nearer; seen from the centre (4, 6) of players at (4, 4) and (4, 8), (7, 6) is.
APART = [(2, 3, 1), (7, 6, 1)]

CASES = [
    ('H1 closest food, row first', H1, observation([(1, 4, 1), (4, 8, 1)]), NORTH),
    ('H1 closest food south-east, row first', H1, observation([(6, 7, 2)]), SOUTH),
    ('H1 same row east', H1, observation([(4, 7, 1)]), EAST),
    ('H1 same row west', H1, observation([(4, 1, 1)]), WEST),
    ('H1 loads a 4-adjacent food of any level', H1, observation([(3, 4, 4), (8, 8, 1)]), LOAD),
    ('H1 diagonal food is not adjacent', H1, observation([(5, 5, 1)]), SOUTH),
    ('H1 tie goes to the lowest slot', H1, observation([(2, 4, 1), (6, 4, 1)]), NORTH),
    ('H1 tie goes to the lowest slot (reversed)', H1, observation([(6, 4, 1), (2, 4, 1)]), SOUTH),
    ('H1 ignores level-0 slots', H1, observation([(4, 5, 0), (8, 4, 1)]), SOUTH),
    ('H1 ignores the other player position', H1, observation(APART, other=(4, 8, 1)), NORTH),
    ('H2 closest to the centre', H2, observation(APART, other=(4, 8, 1)), SOUTH),
    ('H2 unseen other: centre is itself', H2, observation(APART), NORTH),
    # Players at cols 4 and 7: mean 5.5 rounds to 6 (half to even), so (4, 9) beats (4, 2).
    ('H2 centre rounds 5.5 to 6', H2, observation([(4, 2, 1), (4, 9, 1)], other=(4, 7, 1)), EAST),
    # Players at cols 4 and 5: mean 4.5 rounds to 4, so (4, 1) beats (4, 8).
    ('H2 centre rounds 4.5 to 4', H2, observation([(4, 1, 1), (4, 8, 1)], other=(4, 5, 1)), WEST),
    ('H3 skips food above its level', H3, observation([(3, 4, 2), (8, 4, 1)]), SOUTH),
    ('H3 loads food at its level', H3, observation([(3, 4, 2), (8, 4, 1)], me=(4, 4, 2)), LOAD),
    # The row move's next cell (5, 4) holds a food (too high to target): take the column move.
    ('H3 blocked row move: column instead', H3, observation([(5, 4, 2), (7, 6, 1)]), EAST),
    # Blocked column move with a free row move keeps the row move.
    ('H3 free row move first', H3, observation([(4, 5, 2), (7, 6, 1)]), SOUTH),
    ('H4 skips food above the team level', H4, observation([(7, 6, 3), (2, 3, 2)], other=(4, 8, 1)), NORTH),
    ('H4 team of 1 + 2 can load level 3', H4, observation([(7, 6, 3), (2, 3, 2)], other=(4, 8, 2)), SOUTH),
    ('H4 unseen other: own level only', H4, observation([(3, 4, 2), (8, 4, 1)]), SOUTH),
    ('H4 seen other adds its level', H4, observation([(3, 4, 2), (8, 4, 1)], other=(4, 5, 1)), LOAD),
]

RANDOM_CASES = [
    ('no visible food', H1, observation()),
    ('H2 no visible food', H2, observation(other=(6, 6, 2))),
    ('H3 no food at its level', H3, observation([(6, 6, 2), (1, 1, 3)])),
    ('H4 no food the team can load', H4, observation([(6, 6, 3)], other=(4, 6, 1))),
    # The only move towards (7, 4) is SOUTH, and (5, 4) holds a food.
    ('H3 every move blocked', H3, observation([(5, 4, 2), (7, 4, 1)])),
    ('H4 every move blocked', H4, observation([(5, 4, 2), (7, 4, 1)])),
]


@pytest.mark.parametrize(('name', 'policy', 'obs', 'expected'), CASES, ids=[c[0] for c in CASES])
def test_heuristic_picks_target_and_action(name, policy, obs, expected):
    assert act(policy, obs)[0] == expected, name


@pytest.mark.parametrize(('name', 'policy', 'obs'), RANDOM_CASES, ids=[c[0] for c in RANDOM_CASES])
def test_heuristic_falls_back_to_uniform_random_actions(name, policy, obs):
    actions = act(policy, np.repeat(obs[None], 1200, axis=0), seed=1)
    counts = np.bincount(actions, minlength=6)
    assert counts.size == 6, name
    # Uniform on 0..5: 200 expected per action, standard deviation about 13.
    assert (np.abs(counts - 200) < 65).all(), counts
    np.testing.assert_array_equal(act(policy, np.repeat(obs[None], 1200, axis=0), seed=1), actions)


@pytest.mark.parametrize('variant', range(4), ids=[rule.name for rule in HEURISTIC_RULES])
def test_heuristic_acts_row_by_row_in_a_batch(variant):
    cases = [case for case in CASES if case[1].variant == variant]
    actions = act(FAMILY.member(variant), np.stack([case[2] for case in cases]))
    np.testing.assert_array_equal(actions, [case[3] for case in cases])


def test_family_acts_for_a_mix_of_heuristics_in_one_call():
    variant = np.array([case[1].variant for case in CASES])
    actions, _ = FAMILY.act_as(
        variant,
        np.stack([case[2] for case in CASES]),
        np.zeros((len(CASES), 0), np.float32),
        np.random.default_rng(),
    )
    np.testing.assert_array_equal(actions[:, 0], [case[3] for case in CASES])


def test_heuristic_opponents_are_h1_to_h4():
    members = heuristic_opponents()
    assert [m.id for m in members] == [0, 1, 2, 3]
    assert [m.name for m in members] == ['H1', 'H2', 'H3', 'H4']
    for k, member in enumerate(members):
        assert isinstance(member.policy, FamilyMember)
        assert isinstance(member.policy, OpponentPolicy)
        assert isinstance(member.policy.family, ForagingHeuristics)
        assert member.policy.variant == k
        assert member.policy.state_size == 0
        assert member.description
        assert '\n' not in member.description
    assert len({m.description for m in members}) == 4


def test_opponent_set_runs_each_heuristic_on_its_copies():
    opponents = OpponentSet(heuristic_opponents())
    ids = np.array([case[1].variant for case in CASES])
    observations = np.stack([case[2] for case in CASES])
    actions, state = opponents.act(
        ids, observations, opponents.initial_state(ids.size), np.random.default_rng(0)
    )
    assert state.shape == (ids.size, 0)
    np.testing.assert_array_equal(actions[:, 0], [case[3] for case in CASES])


def team_returns(policy, seed, episodes=100):
    """Mean team return of the first episode of each copy, both agents played by ``policy``."""
    env = BatchedLevelBasedForaging(episodes, seed=seed)
    start = env.reset()
    observation, opponent_observation = start.observation, start.opponent_observation
    rng = np.random.default_rng(seed)
    empty = np.zeros((episodes, 0), dtype=np.float32)
    finished = np.zeros(episodes, dtype=np.bool_)
    returns = np.zeros(episodes)
    while not finished.all():
        if policy is None:
            action, opponent = rng.integers(0, 6, size=(2, episodes, 1))
        else:
            action, _ = policy.act(observation, empty, rng)
            opponent, _ = policy.act(opponent_observation, empty, rng)
        step = env.step(action, opponent)
        observation, opponent_observation = step.observation, step.opponent_observation
        first = step.done & ~finished
        returns[first] = (step.episode_return + step.opponent_episode_return)[first]
        finished |= step.done
    return float(returns.mean())


@pytest.mark.parametrize('policy', [H1, H2, H3, H4], ids=[rule.name for rule in HEURISTIC_RULES])
def test_paired_heuristics_forage_far_better_than_random_play(policy):
    # Measured over 5 seeds x 100 episodes: heuristic pairs 0.20-0.26, random play 0.027-0.039.
    heuristic = team_returns(policy, seed=0)
    random = team_returns(None, seed=0)
    assert heuristic > 0.15, heuristic
    assert random < 0.08, random
