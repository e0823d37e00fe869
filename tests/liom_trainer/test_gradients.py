"""The update's hand-derived gradient equals autograd's gradient of the loss it is derived from."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from liom_env_node.environments import builtin_environment
from liom_trainer.config import TrainConfig
from liom_trainer.gradients import ActingRecord, AdvantageFn, Noise
from liom_trainer.learner import Chunk, Learner, chunk_arrays, step_arrays
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner

_NORMALISED_TARGETS = {
    'return_normalization': True,
    'reward_normalization': False,
    'bootstrap_truncated': False,
}
"""The authors' normalised value targets (the default preset scales rewards instead)."""


def _collector(env: str, method_name: str, **options: object) -> tuple[Learner, RolloutCollector]:
    config = TrainConfig(env=env, method=method_name, seed=3, **options)  # type: ignore[arg-type]
    spec = builtin_environment(env)
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 6, 3), learner.model, method(method_name), True)
    actor.reset(3, stagger=25)  # episode starts at several steps of a chunk
    collector = RolloutCollector(actor, config.rollout_length)
    for _ in range(3):
        learner.update(collector.collect())  # weights away from their initialisation
    return learner, collector


def _learner_and_chunk(env: str, method_name: str, **options: object) -> tuple[Learner, Chunk]:
    learner, collector = _collector(env, method_name, **options)
    chunk = replace(collector.collect(), acting=None)
    # Episode starts and ends anywhere in the chunk, and a non-zero initial state: every path of
    # the recurrence and of GAE is exercised (the gradient must match for any data).
    rng = np.random.default_rng(0)
    start = torch.from_numpy(rng.random(chunk.episode_start.shape) < 0.3)
    done = torch.from_numpy(rng.random(chunk.done.shape) < 0.3)
    truncation = torch.from_numpy(rng.normal(size=chunk.done.shape).astype(np.float32)) * done
    return learner, replace(
        chunk, episode_start=start, done=done, truncation_value=truncation, truncated=done
    )


def _gradients(learner: Learner) -> list[torch.Tensor]:
    return [flat.grad.clone() for flat in learner.optimizer.flat if flat.grad is not None]


def _hand(learner: Learner, chunk: Chunk, record: ActingRecord | None, noise: Noise | None) -> np.ndarray:
    """The hand gradient into the learner's buffers; its metrics."""
    assert learner.hand_gradients is not None

    def targets(value: np.ndarray, next_value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        advantage, returns, _, _ = learner.a2c_targets(chunk, value, next_value)
        return advantage, returns

    learner.optimizer.zero_grad()
    return learner.hand_gradients.compute(chunk_arrays(chunk), record, noise, targets)


@pytest.mark.parametrize('env', ['speaker_listener', 'double_speaker_listener', 'level_based_foraging'])
@pytest.mark.parametrize('method_name', ['liom', 'fiom', 'nom', 'liom_act_rew', 'nom_id'])
def test_hand_gradient_equals_autograd(env, method_name):
    learner, chunk = _learner_and_chunk(env, method_name)
    noise = learner.draw_noise(chunk.action.shape[0] * chunk.action.shape[1])
    learner.optimizer.zero_grad()
    total, expected_metrics = learner.loss(chunk, noise)
    total.backward()
    expected = _gradients(learner)
    metrics = _hand(learner, chunk, None, noise)
    hand = _gradients(learner)
    assert len(hand) == (2 if method(method_name).has_opponent_model else 1)
    for want, got in zip(expected, hand, strict=True):
        assert want.abs().max() > 0
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6 * float(want.abs().max()))
    np.testing.assert_allclose(metrics, expected_metrics.numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize(
    'options',
    [
        {'normalize_advantage': True},
        {'value_coef': 0.25, 'entropy_coef': 0.05},
        {'mmd_weight': 3.0, 'mmd_scale': 2.0},
        {'mmd_kernel': 'gaussian'},  # the paper's kernel (the default is imq)
        {'mmd_kernel': 'imq', 'mmd_scale': 3.0, 'mmd_prior_samples': 500},
        {'mmd_prior_samples': 500},  # more prior draws than rows
        {'value_huber_delta': 0.05},  # below the chunk's value errors: the linear part too
        {'reward_normalization': False, 'bootstrap_truncated': False},
        _NORMALISED_TARGETS,
        {'action_reconstruction_weight': 0.3},
        {'latent_sampling': False},
        {'separate_vae_clipping': True, 'init': 'torch'},
        {'decoder_reads_observation': False},
        {'encoder_input_scale': 10.0},
    ],
)
def test_hand_gradient_follows_the_loss_options(options):
    learner, chunk = _learner_and_chunk('double_speaker_listener', 'liom', **options)
    noise = learner.draw_noise(chunk.action.shape[0] * chunk.action.shape[1])
    learner.optimizer.zero_grad()
    learner.loss(chunk, noise)[0].backward()
    expected = _gradients(learner)
    _hand(learner, chunk, None, noise)
    for want, got in zip(expected, _gradients(learner), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6 * float(want.abs().max()))


def _gradients_from(learner: Learner, chunk: Chunk, record: ActingRecord | None) -> list[torch.Tensor]:
    noise = learner.draw_noise(chunk.action.shape[0] * chunk.action.shape[1])
    _hand(learner, chunk, record, noise)
    return _gradients(learner)


@pytest.mark.parametrize('env', ['speaker_listener', 'double_speaker_listener'])
@pytest.mark.parametrize('method_name', ['liom', 'fiom', 'nom'])
def test_the_recorded_acting_pass_gives_the_recomputed_gradient(env, method_name):
    learner, collector = _collector(env, method_name)
    for _ in range(6):  # past the staggered episode ends
        chunk = collector.collect()
        assert chunk.acting is not None
        assert chunk.acting.model_revision == learner.model.revision
        generator_state = learner.generator.get_state()
        recorded = _gradients_from(learner, chunk, chunk.acting)
        learner.generator.set_state(generator_state)
        replayed = _gradients_from(learner, chunk, None)
        for want, got in zip(replayed, recorded, strict=True):
            torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6 * float(want.abs().max()))
        learner.update(chunk)


def test_a_record_from_other_weights_is_not_used():
    learner, collector = _collector('speaker_listener', 'liom')
    chunk = collector.collect()
    assert chunk.acting is not None
    learner.update(collector.collect())  # the chunk's record is now one step stale
    twin, _ = _collector('speaker_listener', 'liom')
    twin.model.load_state_dict(learner.model.state_dict())
    assert twin.decoder is not None
    assert learner.decoder is not None
    twin.decoder.load_state_dict(learner.decoder.state_dict())
    for group, state in enumerate(learner.optimizer.state):
        if state is not None:
            twin.optimizer.load_state(group, state)  # (a copy: the moments are not shared)
    twin.generator.set_state(learner.generator.get_state())
    twin.return_statistics, twin.reward_scaler = learner.return_statistics, learner.reward_scaler
    twin.vae_history.clear()
    twin.vae_history.extend(learner.vae_history)
    # A stale record that would give garbage if it were used.
    garbage = chunk.acting._replace(policy_output=np.zeros_like(chunk.acting.policy_output))
    learner.update(replace(chunk, acting=garbage))
    twin.update(replace(chunk, acting=None))
    for mine, theirs in zip(learner.model.parameters(), twin.model.parameters(), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=0, atol=0)


@pytest.mark.parametrize(
    ('method_name', 'options'),
    [
        ('liom', _NORMALISED_TARGETS),
        ('nom', _NORMALISED_TARGETS),
        ('liom', {'vae_replay': 2, **_NORMALISED_TARGETS}),
        ('liom', {'vae_replay': 0, 'vae_replay_steps': 12, **_NORMALISED_TARGETS}),
    ],
)
def test_an_autograd_update_takes_the_step_of_the_hand_gradient(method_name, options):
    hand, chunk = _learner_and_chunk('speaker_listener', method_name, **options)
    twin, _ = _learner_and_chunk('speaker_listener', method_name, gradients='autograd', **options)
    assert twin.hand_gradients is None
    generator = hand.generator.get_state()
    twin.generator.set_state(generator)
    hand_metrics = hand.update(chunk)
    twin_metrics = twin.update(chunk)
    np.testing.assert_allclose(twin_metrics, hand_metrics, rtol=1e-4, atol=1e-6)
    for mine, theirs in zip(hand.model.parameters(), twin.model.parameters(), strict=True):
        torch.testing.assert_close(theirs, mine, rtol=1e-4, atol=1e-6)
    assert hand.return_statistics is not None
    assert twin.return_statistics is not None
    np.testing.assert_allclose(
        twin.return_statistics.to_array(), hand.return_statistics.to_array(), rtol=1e-5
    )
    # Every update so far added its chunk's returns: three to warm up, this one.
    assert hand.return_statistics.count == 4 * chunk.reward.numel()


def test_an_option_the_hand_gradient_lacks_is_refused_by_hand_and_taken_by_autograd():
    with pytest.raises(ValueError, match=r'gradients=hand does not cover this configuration \(sigma_max'):
        _collector('speaker_listener', 'liom', sigma_max=0.5, gradients='hand')
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom', sigma_max=0.5)
    assert learner.hand_gradients is None
    encoder = learner.model.encoder
    assert encoder is not None
    before = [p.detach().clone() for p in encoder.parameters()]
    learner.update(chunk)
    assert any(not torch.equal(b, p) for b, p in zip(before, encoder.parameters(), strict=True))


@pytest.mark.parametrize(('trains_encoder', 'input_scale'), [(True, 1.0), (False, 1.0), (True, 10.0)])
def test_hand_gradient_with_earlier_chunks_in_the_vae_batch_equals_autograd(trains_encoder, input_scale):
    learner, chunk = _learner_and_chunk(
        'speaker_listener',
        'liom',
        vae_replay=3,
        vae_replay_trains_encoder=trains_encoder,
        encoder_input_scale=input_scale,
    )
    assert len(learner.vae_history) == 3  # the three warm-up updates' chunks
    vae_chunk = learner.vae_batch(chunk)
    assert vae_chunk.action.shape[1] == 4 * chunk.action.shape[1]
    assert vae_chunk.encoder_input is not None
    torch.testing.assert_close(vae_chunk.encoder_input[:, : chunk.action.shape[1]], chunk.encoder_input)
    noise = learner.draw_noise(vae_chunk.action.shape[0] * vae_chunk.action.shape[1])
    learner.optimizer.zero_grad()
    total, expected_metrics = learner.loss(chunk, noise, None, vae_chunk)
    total.backward()
    expected = _gradients(learner)
    assert learner.hand_gradients is not None
    learner.optimizer.zero_grad()
    metrics = learner.hand_gradients.compute(
        chunk_arrays(chunk), None, noise, _plain_targets(learner, chunk), chunk_arrays(vae_chunk)
    )
    for want, got in zip(expected, _gradients(learner), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6 * float(want.abs().max()))
    np.testing.assert_allclose(metrics, expected_metrics.numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize(
    ('vae_replay', 'trains_encoder', 'input_scale'),
    [(0, True, 1.0), (2, True, 1.0), (2, False, 1.0), (0, True, 10.0)],
)
def test_hand_gradient_with_replayed_steps_equals_autograd(vae_replay, trains_encoder, input_scale):
    learner, chunk = _learner_and_chunk(
        'speaker_listener',
        'liom',
        vae_replay=vae_replay,
        vae_replay_steps=12,
        vae_replay_trains_encoder=trains_encoder,
        encoder_input_scale=input_scale,
    )
    hand = learner.hand_gradients
    assert hand is not None
    vae_chunk = learner.vae_batch(chunk)
    replayed = learner.replay_steps(chunk)
    assert replayed is not None
    noise = learner.draw_noise(vae_chunk.action.shape[0] * vae_chunk.action.shape[1] + 12)
    learner.optimizer.zero_grad()
    total, expected_metrics = learner.loss(chunk, noise, None, vae_chunk, replayed)
    total.backward()
    expected = _gradients(learner)
    learner.optimizer.zero_grad()
    metrics = hand.compute(
        chunk_arrays(chunk),
        None,
        noise,
        _plain_targets(learner, chunk),
        None if vae_chunk is chunk else chunk_arrays(vae_chunk),
        step_arrays(replayed),
    )
    for want, got in zip(expected, _gradients(learner), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6 * float(want.abs().max()))
    np.testing.assert_allclose(metrics, expected_metrics.numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize('trains_encoder', [True, False])
def test_the_earlier_chunks_reach_the_encoder_only_if_asked(trains_encoder):
    learner, chunk = _learner_and_chunk(
        'speaker_listener', 'liom', vae_replay=3, vae_replay_trains_encoder=trains_encoder
    )
    vae_chunk = learner.vae_batch(chunk)
    current = chunk.action.shape[1]
    # Other reconstruction targets for the earlier chunks' copies only.
    moved = vae_chunk.opponent_observation.clone()
    moved[:, current:] += 1.0
    other = replace(vae_chunk, opponent_observation=moved)
    noise = learner.draw_noise(vae_chunk.action.shape[0] * vae_chunk.action.shape[1])
    hand = learner.hand_gradients
    encoder, decoder = learner.model.encoder, learner.decoder
    assert hand is not None
    assert encoder is not None
    assert decoder is not None

    def gradients(batch: Chunk) -> tuple[list[np.ndarray], list[np.ndarray]]:
        learner.optimizer.zero_grad()
        hand.compute(chunk_arrays(chunk), None, noise, _plain_targets(learner, chunk), chunk_arrays(batch))
        return (
            [p.grad.numpy().copy() for p in encoder.parameters() if p.grad is not None],
            [p.grad.numpy().copy() for p in decoder.parameters() if p.grad is not None],
        )

    encoder_before, decoder_before = gradients(vae_chunk)
    encoder_after, decoder_after = gradients(other)
    assert any(not np.array_equal(b, a) for b, a in zip(decoder_before, decoder_after, strict=True))
    encoder_same = all(np.array_equal(b, a) for b, a in zip(encoder_before, encoder_after, strict=True))
    assert encoder_same is not trains_encoder


def _plain_targets(learner: Learner, chunk: Chunk) -> AdvantageFn:
    """The learner's A2C targets for ``chunk``, as the hand gradient takes them."""

    def targets(value: np.ndarray, next_value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        advantage, returns, _, _ = learner.a2c_targets(chunk, value, next_value)
        return advantage, returns

    return targets


def test_without_vae_replay_the_vae_batch_is_the_chunk_and_nothing_is_kept():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom', vae_replay=0)
    assert learner.vae_batch(chunk) is chunk
    assert len(learner.vae_history) == 0


def test_the_batched_encoder_replay_equals_acting_step_by_step():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom')
    hand = learner.hand_gradients
    assert hand is not None
    arrays = chunk_arrays(chunk)
    stepwise = hand.replay(arrays)
    batched = hand.replay_encoder(arrays)
    for name, got in batched._asdict().items():
        want = getattr(stepwise, name)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.mark.parametrize(('prior_samples', 'expected'), [(0, 50), (20, 50), (500, 500)])
def test_the_mmd_draws_at_least_one_prior_sample_per_row(prior_samples, expected):
    learner, _ = _learner_and_chunk('speaker_listener', 'liom', mmd_prior_samples=prior_samples)
    noise = learner.draw_noise(50)
    assert noise is not None
    assert noise.epsilon.shape == (50, 15)
    assert noise.prior.shape == (expected, 15)
