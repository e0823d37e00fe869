"""Acting in an arena: recurrent state reset at episode starts, and the chunk the learner recomputes."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from liom_env_node.environments import builtin_environment
from liom_trainer.config import TrainConfig
from liom_trainer.methods import method
from liom_trainer.rollout import ActingStep, ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner


def _actor(env: str, method_name: str, copies: int = 6, seed: int = 3) -> ArenaActor:
    config = TrainConfig(env=env, method=method_name, seed=seed)
    spec = builtin_environment(env)
    learner = build_learner(config, spec, spec.spaces())
    arena = build_arena(config, spec, copies, seed)
    actor = ArenaActor(arena, learner.model, method(method_name))
    actor.reset(seed)
    return actor


@pytest.mark.parametrize('env', ['speaker_listener', 'level_based_foraging'])
def test_encoder_state_and_previous_action_and_reward_reset_exactly_at_episode_starts(env):
    actor = _actor(env, 'liom')
    zero = actor.acting.initial_state(actor.copies)
    assert zero is not None
    starts_seen = continuing_seen = 0
    for _ in range(120):
        start: np.ndarray = actor.episode_start.copy()
        encoder_input = actor.encoder_input()
        assert encoder_input is not None
        if start.any():
            # A fresh episode's input carries no previous action or reward.
            width = actor.observation.shape[1]
            assert not encoder_input[start, width:].any()
        acted = actor.step()
        fresh = actor.acting.step(encoder_input, acted.observation, zero)
        assert fresh.hidden is not None
        assert acted.acting.hidden is not None
        same = np.asarray(np.isclose(acted.acting.hidden, fresh.hidden, atol=1e-6).all(axis=1))
        assert same[start].all()
        assert not same[~start].any()
        starts_seen += int(start.sum())
        continuing_seen += int((~start).sum())
    assert starts_seen >= 2 * actor.copies
    assert continuing_seen > 0


@pytest.mark.parametrize(
    ('env', 'method_name'),
    [('speaker_listener', 'liom'), ('level_based_foraging', 'liom'), ('double_speaker_listener', 'fiom')],
)
def test_the_update_recomputes_exactly_what_the_actor_computed(env, method_name):
    actor = _actor(env, method_name)
    encoder = actor.model.encoder
    assert encoder is not None
    # 7 divides neither horizon (25, 50): episodes start inside chunks, not only at their first step.
    collector = RolloutCollector(actor, 7)
    original_step = actor.step
    acting_means: list[np.ndarray] = []

    def recording_step(trace: bool = False) -> ActingStep:
        acted = original_step(trace)
        assert acted.acting.mean is not None
        acting_means.append(acted.acting.mean)
        return acted

    actor.step = recording_step  # type: ignore[method-assign]
    boundaries_inside = 0
    for _ in range(12):
        acting_means.clear()
        chunk = collector.collect()
        assert chunk.encoder_input is not None
        assert chunk.initial_state is not None
        with torch.no_grad():
            embedding, _ = encoder.sequence(
                chunk.encoder_input[:-1], chunk.episode_start[:-1], chunk.initial_state
            )
        np.testing.assert_allclose(embedding.mean.numpy(), np.stack(acting_means), atol=1e-5)
        boundaries_inside += int(chunk.episode_start[1:-1].any())
    assert boundaries_inside > 0


def test_stagger_cuts_first_episodes_at_spread_lengths_and_counts_only_finished_ones():
    config = TrainConfig(seed=5)
    spec = builtin_environment('speaker_listener')
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 10, 5), learner.model, method('liom'))
    actor.reset(5, stagger=25)
    ends: list[list[int]] = [[] for _ in range(10)]
    collector = RolloutCollector(actor, 5)
    finished = 0
    for chunk_index in range(12):
        chunk = collector.collect()
        finished += len(collector.finished_returns)
        for t, copy in zip(*np.nonzero(chunk.done.numpy()), strict=True):
            ends[copy].append(5 * chunk_index + int(t) + 1)
    first_lengths = [e[0] for e in ends]
    assert first_lengths == [25, 2, 5, 7, 10, 12, 15, 17, 20, 22]
    for e in ends:  # after the cut every episode runs its full horizon
        assert all(b - a == 25 for a, b in itertools.pairwise(e))
    assert finished == sum(len(e) for e in ends) - 9  # the nine cut episodes are not counted


@pytest.mark.parametrize('bootstrap', [True, False])
def test_truncated_steps_carry_the_value_of_the_last_observation(bootstrap):
    config = TrainConfig(seed=6)
    spec = builtin_environment('speaker_listener')
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 3, 6), learner.model, method('liom'), bootstrap)
    actor.reset(6)
    truncations = 0
    for _ in range(30):
        acted = actor.step()
        result = acted.arena.result
        if not result.truncated.any():
            assert not acted.truncation_value.any()
            continue
        truncations += 1
        rows = result.truncated
        if not bootstrap:
            assert not acted.truncation_value.any()
            continue
        width = acted.action.shape[1]
        assert width == 1
        final_input = np.concatenate(
            [
                result.final_observation,
                np.eye(5, dtype=np.float32)[acted.action[:, 0]],
                result.reward[:, None],
            ],
            axis=1,
        )
        assert acted.acting.hidden is not None
        assert acted.acting.cell is not None
        expected = actor.acting.step(
            final_input, result.final_observation, (acted.acting.hidden, acted.acting.cell)
        ).value
        np.testing.assert_allclose(acted.truncation_value[rows], expected[rows], rtol=1e-6)
        assert not acted.truncation_value[~rows].any()
    assert truncations == 1  # the 25-step horizon ends once in 30 steps


def test_nom_id_reads_the_id_of_the_opponent_of_each_step_and_of_the_episode_that_ended():
    config = TrainConfig(env='speaker_listener', method='nom_id', seed=7, bootstrap_truncated=True)
    spec = builtin_environment('speaker_listener')
    learner = build_learner(config, spec, spec.spaces())
    width = spec.spaces().controlled_observation_dim
    assert learner.model.config.observation_dim == width + 10
    actor = ArenaActor(build_arena(config, spec, 4, 7), learner.model, method('nom_id'), True)
    actor.reset(7)
    played: list[np.ndarray] = [actor.arena.opponent_id.copy()]
    checked_ends = 0
    for _ in range(60):
        acted = actor.step()
        # Each step's policy input is o1 followed by the one-hot id of the opponent playing it.
        np.testing.assert_array_equal(acted.observation[:, width:], np.eye(10)[acted.arena.opponent_id])
        np.testing.assert_array_equal(acted.arena.opponent_id, played[-1])
        result = acted.arena.result
        rows = result.truncated
        if rows.any():
            # The last observation's value is taken with the id of the episode that ended.
            final = np.concatenate(
                [result.final_observation[rows], np.eye(10)[acted.arena.opponent_id[rows]]], 1
            )
            value = actor.acting.step(None, final.astype(np.float32), None).value
            np.testing.assert_allclose(acted.truncation_value[rows], value, rtol=1e-6)
            checked_ends += 1
        played.append(actor.arena.opponent_id.copy())
    assert checked_ends >= 2
    assert len({tuple(p) for p in played}) > 1  # new episodes brought other opponents
