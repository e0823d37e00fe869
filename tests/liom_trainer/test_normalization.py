"""Running return statistics, and the A2C targets they standardise, against direct computations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from liom_env_node.environments import builtin_environment
from liom_trainer.config import TrainConfig
from liom_trainer.losses import generalized_advantages
from liom_trainer.methods import method
from liom_trainer.normalization import ReturnStatistics
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner


@pytest.mark.parametrize('sizes', [(50,), (1, 7, 50), (3, 3, 3, 200)])
def test_running_statistics_equal_those_of_all_the_data_at_once(sizes):
    rng = np.random.default_rng(len(sizes))
    batches = [rng.normal(loc=-20.0 + 5 * k, scale=1.0 + k, size=size) for k, size in enumerate(sizes)]
    statistics = ReturnStatistics()
    for batch in batches:
        statistics = statistics.updated(batch.astype(np.float32))
    everything = np.concatenate([b.astype(np.float32).astype(np.float64) for b in batches])
    assert statistics.count == everything.size
    assert statistics.mean == pytest.approx(everything.mean(), rel=1e-9)
    assert statistics.variance == pytest.approx(everything.var(), rel=1e-9)


def test_standardise_and_restore_are_inverse_and_start_as_identity():
    values = np.array([-3.0, 0.5, 12.0], np.float32)
    np.testing.assert_allclose(ReturnStatistics().standardise(values), values, rtol=1e-6)
    statistics = ReturnStatistics().updated(np.array([1.0, 2.0, 6.0], np.float32))
    np.testing.assert_allclose(statistics.restore(statistics.standardise(values)), values, rtol=1e-6)
    np.testing.assert_allclose(statistics.standardise(np.array([3.0], np.float32)), [0.0], atol=1e-7)


@pytest.mark.parametrize(
    ('values', 'match'),
    [
        ([1.0, 2.0], r'must be \(count >= 0, mean, variance >= 0\), got \[1\.0, 2\.0\]'),
        ([1, 0, -1], 'variance'),
    ],
)
def test_bad_stored_statistics_are_refused(values, match):
    with pytest.raises(ValueError, match=match):
        ReturnStatistics.from_array(np.array(values, np.float64))


def test_normalised_targets_follow_the_authors_recipe():
    config = TrainConfig(
        num_envs=4, return_normalization=True, reward_normalization=False, bootstrap_truncated=False
    )
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 4, 1), learner.model, method(config.method))
    actor.reset(1)
    collector = RolloutCollector(actor, config.rollout_length)
    for _ in range(6):  # statistics away from their start; an episode end inside a chunk
        learner.update(collector.collect())
    chunk = collector.collect()
    done = chunk.done.clone()
    done[2, 1] = True
    chunk = replace(chunk, done=done)
    statistics = learner.return_statistics
    assert statistics is not None
    assert statistics.count > 0
    rng = np.random.default_rng(0)
    value = rng.normal(size=(5, 4)).astype(np.float32)
    next_value = rng.normal(size=4).astype(np.float32)
    advantage, returns, updated, _ = learner.a2c_targets(chunk, value, next_value)
    # Directly: values back to reward units, GAE on the rewards, returns standardised afterwards.
    std = np.sqrt(statistics.variance + 1e-8)
    raw = value * std + statistics.mean
    raw_next = next_value * std + statistics.mean
    gae = generalized_advantages(
        chunk.reward.numpy(), raw, raw_next, done.numpy(), config.gamma, config.gae_lambda
    )
    raw_returns = gae + raw
    history_count = statistics.count + raw_returns.size
    mean = (statistics.mean * statistics.count + raw_returns.sum()) / history_count
    assert updated is not None
    assert updated.count == history_count
    assert updated.mean == pytest.approx(mean, rel=1e-6)
    expected = (raw_returns - updated.mean) / np.sqrt(updated.variance + 1e-8)
    np.testing.assert_allclose(returns, expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(advantage, expected - value, rtol=1e-4, atol=1e-5)
    assert learner.return_statistics is statistics  # not stored until an update is taken


def test_the_update_keeps_the_statistics_of_its_chunk_and_a_checkpoint_restores_them(tmp_path):
    from liom_trainer.checkpoint import TrainingProgress, load_training_checkpoint, save_training_checkpoint

    config = TrainConfig(num_envs=3, return_normalization=True, bootstrap_truncated=False)
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 3, 2), learner.model, method(config.method))
    actor.reset(2)
    chunk = RolloutCollector(actor, config.rollout_length).collect()
    learner.update(chunk)
    assert learner.return_statistics is not None
    assert learner.return_statistics.count == chunk.reward.numel()
    progress = TrainingProgress(15, 0, 1, 0, 1, 0.0)
    save_training_checkpoint(tmp_path / 'c.npz', config, learner, progress)
    twin = build_learner(config, spec, spec.spaces())
    load_training_checkpoint(tmp_path / 'c.npz', twin)
    assert twin.return_statistics == learner.return_statistics


def test_normalised_returns_with_bootstrapped_time_limits_are_refused():
    with pytest.raises(ValueError, match='return_normalization and bootstrap_truncated do not go together'):
        TrainConfig(return_normalization=True, bootstrap_truncated=True)
    assert not TrainConfig(return_normalization=False, bootstrap_truncated=True).return_normalization


def test_orthogonal_initialisation_is_orthogonal_and_the_same_on_any_thread_count():
    spec = builtin_environment('speaker_listener')
    threads = torch.get_num_threads()
    models = []
    try:
        for count in (1, 2):
            torch.set_num_threads(count)
            models.append(build_learner(TrainConfig(seed=5), spec, spec.spaces()).model)
    finally:
        torch.set_num_threads(threads)
    for a, b in zip(models[0].policy.parameters(), models[1].policy.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    policy = models[0].policy
    layer = policy.trunk[0]
    assert isinstance(layer, torch.nn.Linear)
    first = layer.weight.detach().double()  # (128, 13): orthonormal columns times sqrt 2
    torch.testing.assert_close(
        first.T @ first, 2.0 * torch.eye(first.shape[1], dtype=torch.float64), atol=1e-5, rtol=0
    )
    head = policy.head.weight.detach().double()
    assert float(head[:-1].norm(dim=1).max()) == pytest.approx(0.01, rel=1e-4)
    assert float(head[-1].norm()) == pytest.approx(1.0, rel=1e-4)
    assert not policy.head.bias.any()
    torch_init = build_learner(TrainConfig(seed=5, init='torch'), spec, spec.spaces()).model.policy
    assert torch_init.head.bias.abs().sum() > 0


def test_reward_scaler_divides_by_the_std_of_each_copys_discounted_return():
    from liom_trainer.normalization import RewardScaler

    rng = np.random.default_rng(1)
    rewards = [rng.normal(-1.0, 0.5, size=(5, 3)).astype(np.float32) for _ in range(3)]
    starts = [np.zeros((5, 3), np.bool_) for _ in range(3)]
    starts[0][0] = True
    starts[1][2, 1] = True  # copy 1 starts an episode inside the second chunk
    scaler = RewardScaler()
    for reward, start in zip(rewards, starts, strict=True):
        scaler = scaler.updated(reward, start, 0.9)
    # Directly: one running G per copy over the 15 steps, restarted where an episode starts.
    reward, start = np.concatenate(rewards), np.concatenate(starts)
    running, steps = np.zeros(3), []
    for t in range(15):
        running = 0.9 * running * ~start[t] + reward[t]
        steps.append(running.copy())
    seen = np.concatenate(steps)
    assert scaler.statistics.count == seen.size
    assert scaler.scale == pytest.approx(np.sqrt(seen.var() + 1e-8), rel=1e-5)
    assert scaler.discounted is not None
    np.testing.assert_allclose(scaler.discounted, running, rtol=1e-6)
    restarted = scaler.restarted()
    assert restarted.discounted is None
    assert restarted.statistics == scaler.statistics


def test_reward_normalisation_scales_the_targets_and_goes_with_bootstrapping(tmp_path):
    from liom_trainer.checkpoint import TrainingProgress, load_training_checkpoint, save_training_checkpoint

    config = TrainConfig(
        num_envs=3, return_normalization=False, reward_normalization=True, bootstrap_truncated=True
    )
    spec = builtin_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 3, 2), learner.model, method(config.method), True)
    actor.reset(2)
    collector = RolloutCollector(actor, config.rollout_length)
    learner.update(collector.collect())
    chunk = collector.collect()
    scaler = learner.reward_scaler
    assert scaler is not None
    zero = np.zeros((5, 3), np.float32)
    advantage, _, _, updated = learner.a2c_targets(chunk, zero, np.zeros(3, np.float32))
    assert updated is not None
    assert updated.statistics.count == scaler.statistics.count + chunk.reward.numel()
    reward = (chunk.reward.numpy() / updated.scale).astype(np.float32)
    expected = generalized_advantages(reward, zero, np.zeros(3, np.float32), chunk.done.numpy(), 0.99, 0.95)
    np.testing.assert_allclose(advantage, expected, rtol=1e-5, atol=1e-6)
    save_training_checkpoint(tmp_path / 'c.npz', config, learner, TrainingProgress(30, 0, 1, 0, 1, 0.0))
    twin = build_learner(config, spec, spec.spaces())
    load_training_checkpoint(tmp_path / 'c.npz', twin)
    assert twin.reward_scaler is not None
    assert twin.reward_scaler.statistics == scaler.statistics


@pytest.mark.parametrize(
    ('options', 'match'),
    [
        (
            {'return_normalization': True, 'reward_normalization': False, 'bootstrap_truncated': False},
            'returns',
        ),
        ({'reward_normalization': True}, 'rewards'),
    ],
)
def test_a_checkpoint_without_the_statistics_a_learner_needs_is_refused(tmp_path, options, match):
    from liom_msgs_py.archive import ArchiveError
    from liom_trainer.checkpoint import TrainingProgress, load_training_checkpoint, save_training_checkpoint

    spec = builtin_environment('speaker_listener')
    plain = TrainConfig(return_normalization=False, reward_normalization=False)
    save_training_checkpoint(
        tmp_path / 'c.npz',
        plain,
        build_learner(plain, spec, spec.spaces()),
        TrainingProgress(0, 0, 0, 0, 0, 0.0),
    )
    learner = build_learner(TrainConfig(**options), spec, spec.spaces())
    with pytest.raises(ArchiveError, match=f'no {match} statistics, but this learner normalises {match}'):
        load_training_checkpoint(tmp_path / 'c.npz', learner)
