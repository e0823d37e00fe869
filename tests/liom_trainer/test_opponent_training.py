"""Tests of liom_trainer.opponent_training and opponent_report, and of the shipped RL opponents."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from liom_env_node.environments import (
    FORAGING_HELD_OUT_POLICY_WEIGHTS,
    FORAGING_POLICY_WEIGHTS,
    builtin_environment,
)
from liom_env_node.message_maps import HELD_OUT_MESSAGE_MAPS, HELD_OUT_NAVIGATOR_WEIGHTS, NAVIGATOR_WEIGHTS
from liom_env_node.pairs import UniformRandomPolicy, play_pair
from liom_env_node.trained_policies import (
    PolicyWeights,
    TrainedPolicies,
    load_policy_weights,
    shipped_weights,
)
from liom_trainer.opponent_report import action_distances, member_comparisons
from liom_trainer.opponent_training import (
    PAIR_PLANS,
    OpponentTrainingConfig,
    _same_networks,
    deployed_family,
    evaluate_pair,
    export_policies,
    pair_plan,
    train_opponents,
    train_pair,
)
from liom_trainer.run_lock import RunDirectoryBusyError, RunDirectoryLock


def tiny(env: str, **changes) -> OpponentTrainingConfig:
    small = {'total_steps': 1000, 'eval_every_steps': 500, 'eval_episodes': 4, 'hidden_size': 16}
    return OpponentTrainingConfig.recommended(env, **{**small, **changes})


@pytest.mark.parametrize('env', list(PAIR_PLANS))
def test_retraining_a_pair_gives_the_same_weights(tmp_path: Path, env: str) -> None:
    first = train_pair(tiny(env), 1, tmp_path / 'a.csv', report=lambda line: None)
    second = train_pair(tiny(env), 1, tmp_path / 'b.csv', report=lambda line: None)
    other_seed = train_pair(tiny(env, seed=1), 1, tmp_path / 'c.csv', report=lambda line: None)
    for (w, b), (w2, b2), (w3, _) in zip(first.layers, second.layers, other_seed.layers, strict=True):
        np.testing.assert_array_equal(w, w2)
        np.testing.assert_array_equal(b, b2)
        assert not np.array_equal(w, w3)

    def logged(name: str) -> list[list[str]]:  # the evaluations, without the wall time
        return [line.split(',')[:3] for line in (tmp_path / name).read_text().splitlines()]

    assert logged('a.csv') == logged('b.csv')
    assert first.names == tuple(
        f'navigator-{m}' if env == 'double_speaker_listener' else f'rl-{m - 4}'
        for m in PAIR_PLANS[env].pairs[1]
    )


def test_the_exported_policy_is_the_learners_actor(tmp_path: Path) -> None:
    from liom_trainer.opponent_training import _new_learner

    config = tiny('level_based_foraging')
    spec = builtin_environment(config.env)
    learners = [_new_learner(config, spec, seed) for seed in (3, 4)]
    weights = export_policies(learners, ['a', 'b'], {})
    observation = torch.randn(9, 18)
    family = TrainedPolicies(weights)
    for member, learner in enumerate(learners):
        logits, _ = learner.model.policy.logits_and_value(observation)
        ours = family.logits(np.full(9, member), observation.numpy())
        np.testing.assert_allclose(ours, logits.detach().numpy(), rtol=1e-5, atol=1e-5)


def test_pairs_already_trained_with_the_same_settings_are_kept(tmp_path: Path) -> None:
    config = tiny('level_based_foraging', total_steps=500)
    assert train_opponents(config, tmp_path, pairs=[0], report=lambda line: None) is None
    first = (tmp_path / 'pair0.npz').stat().st_mtime_ns
    merged = train_opponents(config, tmp_path, report=lambda line: None)
    assert merged is not None
    assert (tmp_path / 'pair0.npz').stat().st_mtime_ns == first
    assert merged.names == ('rl-0', 'rl-1', 'rl-2', 'rl-3', 'rl-4', 'rl-5')
    changed = tiny('level_based_foraging', total_steps=500, seed=5)
    assert train_opponents(changed, tmp_path, pairs=[0], report=lambda line: None) is None
    assert (tmp_path / 'pair0.npz').stat().st_mtime_ns != first


def test_a_directory_another_opponent_training_holds_is_refused_untouched(tmp_path: Path) -> None:
    with RunDirectoryLock(tmp_path), pytest.raises(RunDirectoryBusyError, match=rf'{tmp_path} is in use'):
        train_opponents(tiny('level_based_foraging', total_steps=500), tmp_path, report=lambda line: None)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ('changes', 'match'),
    [
        ({'env': 'speaker_listener'}, 'env must be one of double_speaker_listener, level_based_foraging'),
        ({'env': 'level_based_foraging', 'total_steps': 0}, 'total_steps must be at least 1, got 0'),
        ({'env': 'level_based_foraging', 'keep': 'first'}, "keep must be one of best, last, got 'first'"),
        (
            {'env': 'level_based_foraging', 'opponent_set': 'unseen'},
            "opponent_set must be one of training, held_out, got 'unseen'",
        ),
    ],
)
def test_bad_opponent_training_settings_are_refused(changes, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        OpponentTrainingConfig(**changes)


@pytest.mark.parametrize('env', list(PAIR_PLANS))
def test_a_pair_ships_the_weights_of_its_best_evaluation(tmp_path: Path, env: str) -> None:
    def trained(name: str, **changes) -> PolicyWeights:
        # A large step size, so that the tiny pairs' evaluations differ; with seed 1 each
        # environment's best is inside the run (at 1,000-1,750 steps here).
        settings = {'total_steps': 3000, 'eval_every_steps': 250, 'a2c_learning_rate': 0.01, 'seed': 1}
        config = tiny(env, **{**settings, **changes})
        return train_pair(config, 0, tmp_path / f'{name}.csv', report=lambda line: None)

    best = trained('best')
    rows = [line.split(',') for line in (tmp_path / 'best.csv').read_text().splitlines()[1:]]
    steps, returns = [int(r[0]) for r in rows], [float(r[1]) for r in rows]
    kept = best.provenance['kept_step']
    assert kept == steps[int(np.argmax(returns))]
    assert best.provenance['kept_team_return'] == pytest.approx(max(returns), rel=1e-5)
    assert 0 < kept < 3000, returns  # the precondition of the two checks below
    # The same training stopped at that step, bit for bit; the last weights are others.
    assert _same_networks(trained('stopped', total_steps=kept, keep='last'), best)
    last = trained('last', keep='last')
    assert last.provenance['kept_step'] == 3000
    assert not _same_networks(last, best)


def test_pairs_that_do_not_exist_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r'level_based_foraging has pairs 0..2, got 3'):
        train_pair(tiny('level_based_foraging'), 3, tmp_path / 'log.csv')


def test_the_command_refuses_an_environment_without_trained_opponents() -> None:
    done = subprocess.run(
        [sys.executable, '-m', 'liom_trainer.cli', 'train-opponents', '--env', 'speaker_listener'],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert "invalid choice: 'speaker_listener'" in done.stderr


# --- the shipped weights ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ('file', 'opponent_set'), [(NAVIGATOR_WEIGHTS, 'training'), (HELD_OUT_NAVIGATOR_WEIGHTS, 'held_out')]
)
def test_every_shipped_navigator_beats_random_navigation_with_its_partner(
    file: str, opponent_set: str
) -> None:
    weights = load_policy_weights(shipped_weights(file))
    comparisons = member_comparisons(
        'double_speaker_listener', weights, episodes=300, seed=11, opponent_set=opponent_set
    )
    assert [c.member for c in comparisons] == list(range(10))
    for comparison in comparisons:
        assert comparison.separated, comparison.member
        assert comparison.margin > 2.0, (comparison.member, comparison.margin)


@pytest.mark.parametrize(
    ('file', 'opponent_set', 'first'),
    [(FORAGING_POLICY_WEIGHTS, 'training', 4), (FORAGING_HELD_OUT_POLICY_WEIGHTS, 'held_out', 2)],
)
def test_every_shipped_foraging_policy_loads_far_more_food_than_random_play(
    file: str, opponent_set: str, first: int
) -> None:
    weights = load_policy_weights(shipped_weights(file))
    comparisons = member_comparisons(
        'level_based_foraging', weights, episodes=300, seed=12, opponent_set=opponent_set
    )
    assert [c.member for c in comparisons] == list(range(first, first + 6))
    random = UniformRandomPolicy((6,))
    random_play = play_pair(builtin_environment('level_based_foraging'), random, random, 600, seed=12)
    for comparison in comparisons:
        # Better than with itself replaced by random actions (its partner still trained) ...
        assert comparison.separated, comparison.member
        # ... and far better than random play by both.
        assert comparison.trained.mean() > 4.0 * random_play.team_return.mean(), comparison.member


@pytest.mark.parametrize(
    ('file', 'opponent_set', 'first'),
    [(FORAGING_POLICY_WEIGHTS, 'training', 4), (FORAGING_HELD_OUT_POLICY_WEIGHTS, 'held_out', 2)],
)
def test_shipped_foraging_policies_differ_from_each_other_and_from_the_heuristics(
    file: str, opponent_set: str, first: int
) -> None:
    weights = load_policy_weights(shipped_weights(file))
    spec = builtin_environment('level_based_foraging')
    plan = pair_plan('level_based_foraging', opponent_set)
    family = deployed_family('level_based_foraging', weights, plan.members, opponent_set)
    observations = evaluate_pair(spec, family.member(0), family.member(1), 100, seed=13).observations
    distance = action_distances(weights, observations, opponent_set=opponent_set)
    assert distance.shape == (first + 6, first + 6)
    np.testing.assert_allclose(np.diag(distance), 0.0, atol=1e-12)
    trained = distance[first:, first:][~np.eye(6, dtype=bool)]
    assert trained.min() > 0.1
    assert distance[first:, :first].min() > 0.1


def test_the_held_out_foraging_policies_are_not_the_training_ones() -> None:
    seen = load_policy_weights(shipped_weights(FORAGING_POLICY_WEIGHTS))
    held_out = load_policy_weights(shipped_weights(FORAGING_HELD_OUT_POLICY_WEIGHTS))
    spec = builtin_environment('level_based_foraging')
    family = deployed_family('level_based_foraging', seen, PAIR_PLANS['level_based_foraging'].members)
    observations = evaluate_pair(spec, family.member(0), family.member(1), 100, seed=15).observations
    both = PolicyWeights(
        seen.names + held_out.names,
        tuple(
            (np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]]))
            for a, b in zip(seen.layers, held_out.layers, strict=True)
        ),
        seen.action_sizes,
        {},
    )
    distance = action_distances(both, observations)[4:, 4:]
    assert distance[:6, 6:].min() > 0.1  # every held-out policy acts unlike every training one


def test_shipped_foraging_policies_are_stochastic() -> None:
    opponents = builtin_environment('level_based_foraging').make_opponents()
    observations = evaluate_pair(
        builtin_environment('level_based_foraging'),
        opponents.members[4].policy,
        opponents.members[5].policy,
        50,
        seed=14,
    ).observations[:500]
    for member in opponents.members[4:]:
        state = member.policy.initial_state(len(observations))
        draws = [member.policy.act(observations, state, np.random.default_rng(k))[0] for k in range(2)]
        assert (draws[0] != draws[1]).mean() > 0.05, member.name


@pytest.mark.parametrize('env', list(PAIR_PLANS))
def test_a_held_out_pair_is_another_policy_with_its_own_names_and_file(tmp_path: Path, env: str) -> None:
    held_out = tiny(env, opponent_set='held_out')
    trained = train_pair(held_out, 1, tmp_path / 'held_out.csv', report=lambda line: None)
    seen = train_pair(tiny(env), 1, tmp_path / 'seen.csv', report=lambda line: None)
    assert not _same_networks(trained, seen)  # the seeds differ, not only the names
    members = pair_plan(env, 'held_out').pairs[1]
    expected = (
        tuple(f'held-out-navigator-{m}' for m in members)
        if env == 'double_speaker_listener'
        else tuple(f'held-out-rl-{m - 2}' for m in members)
    )
    assert trained.names == expected
    assert held_out.weights_file.endswith(
        '_held_out_navigators.npz' if env == 'double_speaker_listener' else '_held_out_policies.npz'
    )
    assert trained.provenance['config']['opponent_set'] == 'held_out'


def test_held_out_navigators_speak_with_the_held_out_maps(tmp_path: Path) -> None:
    weights = train_pair(
        tiny('double_speaker_listener', opponent_set='held_out'),
        0,
        tmp_path / 'pair.csv',
        report=lambda _: None,
    )
    family = deployed_family('double_speaker_listener', weights, (0, 1), 'held_out')
    colours = np.arange(6) % 3
    observation = np.zeros((6, 16), np.float32)
    observation[np.arange(6), 8 + colours] = 1.0
    variant = np.arange(6) // 3
    actions, _ = family.act_as(variant, observation, np.zeros((6, 0), np.float32), np.random.default_rng(0))
    np.testing.assert_array_equal(actions[:, 1], HELD_OUT_MESSAGE_MAPS[variant, colours])
