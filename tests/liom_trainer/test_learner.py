"""The update: which parameters each loss reaches, what the decoder reads, and that it optimises."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch

from liom_agent_node.agent_model import AgentModel, AgentModelConfig
from liom_agent_node.encoder import EncoderState
from liom_agent_node.inference import NumpyActing
from liom_env_node.environments import builtin_environment
from liom_msgs_py.actions import sample_actions
from liom_trainer.config import TrainConfig
from liom_trainer.learner import METRICS, Chunk, Learner, ReplayedSteps
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner


def _learner_and_chunk(env: str, method_name: str, seed: int = 0, **options: Any) -> tuple[Learner, Chunk]:
    config = TrainConfig(env=env, method=method_name, seed=seed, **options)
    spec = builtin_environment(env)
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 4, seed), learner.model, method(method_name))
    actor.reset(seed)
    return learner, RolloutCollector(actor, config.rollout_length).collect()


@pytest.mark.parametrize('env', ['speaker_listener', 'double_speaker_listener', 'level_based_foraging'])
def test_rl_loss_reaches_the_policy_only_and_vae_loss_the_encoder_and_decoder_only(env):
    learner, chunk = _learner_and_chunk(env, 'liom')
    model, decoder = learner.model, learner.decoder
    assert model.encoder is not None
    assert decoder is not None
    # Everything the A2C loss is made of (logits and values on [o1, mu(z)]) reaches the policy only.
    learner.optimizer.zero_grad()
    embedding = learner.embed(chunk)
    logits, values = model.policy.logits_and_value(model.policy_input(chunk.observation, embedding))
    values.sum().backward(retain_graph=True)
    logits.sum().backward()
    encoder_grad = sum(p.grad.abs().sum().item() for p in model.encoder.parameters() if p.grad is not None)
    policy_grad = sum(p.grad.abs().sum().item() for p in model.policy.parameters() if p.grad is not None)
    assert encoder_grad == 0.0
    assert policy_grad > 0.0
    # The VAE loss's inputs (decoder outputs on z) reach encoder and decoder, never the policy.
    learner.optimizer.zero_grad()
    assert embedding is not None
    rows = chunk.action.shape[0] * chunk.action.shape[1]
    z = embedding.mean[:-1].reshape(rows, -1)
    reconstruction = (
        decoder.observation(z).sum()
        + decoder.action(chunk.opponent_observation.reshape(rows, -1), z).logits.sum()
    )
    reconstruction.backward()
    assert sum(p.grad.abs().sum().item() for p in model.policy.parameters() if p.grad is not None) == 0.0
    assert sum(p.grad.abs().sum().item() for p in model.encoder.parameters() if p.grad is not None) > 0.0


def test_one_update_moves_only_parameters_with_gradient_and_reports_every_metric():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom')
    before = {name: p.detach().clone() for name, p in learner.model.named_parameters()}
    metrics = learner.update(chunk)
    assert metrics.shape == (len(METRICS),)
    assert np.isfinite(metrics).all()
    changed = {name for name, p in learner.model.named_parameters() if not torch.equal(before[name], p)}
    assert any(name.startswith('policy.') for name in changed)
    assert any(name.startswith('encoder.') for name in changed)


def test_the_decoder_action_head_reads_the_opponents_observation_and_z():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom')
    assert learner.decoder is not None
    seen: list[torch.Tensor] = []
    first_layer = learner.decoder.action_net[0]
    handle = first_layer.register_forward_hook(
        lambda _module, inputs, _output: seen.append(inputs[0].detach())
    )
    try:
        # The autograd loss is the definition the update's hand gradient is held to (test_gradients).
        learner.loss(chunk, learner.draw_noise(chunk.action.shape[0] * chunk.action.shape[1]))
    finally:
        handle.remove()
    assert len(seen) == 1
    steps, copies = chunk.action.shape[:2]
    width = chunk.opponent_observation.shape[-1]
    torch.testing.assert_close(seen[0][:, :width], chunk.opponent_observation.reshape(steps * copies, width))
    assert seen[0].shape[1] == width + learner.model.config.latent_dim


def test_a_decoder_that_does_not_read_the_observation_predicts_the_action_from_z_alone():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom', decoder_reads_observation=False)
    decoder = learner.decoder
    assert decoder is not None
    latent = learner.model.config.latent_dim
    assert decoder.action_net[0].in_features == latent
    rows = chunk.action.shape[0] * chunk.action.shape[1]
    z = torch.randn(rows, latent, generator=torch.Generator().manual_seed(3))
    observation = chunk.opponent_observation.reshape(rows, -1)
    with torch.no_grad():
        read = decoder.action(observation, z).logits
        other = decoder.action(torch.randn_like(observation), z).logits
        moved = decoder.action(observation, z + 1.0).logits
    torch.testing.assert_close(read, other, rtol=0.0, atol=0.0)
    assert not torch.allclose(read, moved)


def test_nom_has_no_opponent_model_and_fiom_reads_the_opponent():
    nom, nom_chunk = _learner_and_chunk('speaker_listener', 'nom')
    assert nom.model.encoder is None
    assert nom.decoder is None
    assert nom_chunk.encoder_input is None
    assert np.isfinite(nom.update(nom_chunk)).all()
    _, fiom_chunk = _learner_and_chunk('speaker_listener', 'fiom')
    assert fiom_chunk.encoder_input is not None
    # FIOM's encoder input is the speaker's observation plus its previous action (one-hot).
    width = fiom_chunk.opponent_observation.shape[-1]
    torch.testing.assert_close(fiom_chunk.encoder_input[:-1, :, :width], fiom_chunk.opponent_observation)


def test_learner_refuses_an_encoder_without_a_decoder():
    learner, _ = _learner_and_chunk('speaker_listener', 'liom')
    with pytest.raises(ValueError, match='both its encoder and its decoder'):
        Learner(learner.model, None, learner.config, torch.Generator())


@pytest.mark.parametrize('episode_length', [1, 5])
def test_learner_solves_a_contextual_bandit(episode_length):
    # Reward 1 for action 0, -1 for action 1 when the first observation entry is positive, 0 else:
    # the optimum (mean reward 1) needs the observation, the action and the episode ends right.
    config = TrainConfig(method='nom', a2c_warmup_steps=0)  # the learner, not the schedule
    model = AgentModel(AgentModelConfig('bandit', 'nom', 3, (5,), 0, 0))
    learner = Learner(model, None, config, torch.Generator().manual_seed(0))
    acting = NumpyActing(model)
    rng = np.random.default_rng(0)
    steps, copies = 5, 10
    done = np.zeros((steps, copies), np.bool_)
    done[episode_length - 1 :: episode_length] = True
    start = np.concatenate([np.ones((1, copies), np.bool_), done])
    mean_reward = []
    for _ in range(800):
        observation = rng.normal(size=(steps + 1, copies, 3)).astype(np.float32)
        action = np.stack(
            [
                sample_actions(
                    acting.step(None, observation[t], None).logits,
                    rng.gumbel(size=(copies, 5)).astype(np.float32),
                    (5,),
                )
                for t in range(steps)
            ]
        )
        reward = (action[..., 0] == 0).astype(np.float32) - (
            (observation[:steps, :, 0] > 0) & (action[..., 0] == 1)
        )
        mean_reward.append(reward.mean())
        learner.update(
            Chunk(
                None,
                torch.from_numpy(observation),
                torch.from_numpy(start),
                torch.from_numpy(action),
                torch.from_numpy(reward.astype(np.float32)),
                torch.from_numpy(done),
                torch.zeros(steps, copies),
                torch.zeros(steps, copies, dtype=torch.bool),
                torch.zeros(steps, copies, 1),
                torch.zeros(steps, copies, 1, dtype=torch.int64),
                None,
            )
        )
    assert np.mean(mean_reward[:20]) < 0.4  # near-uniform start: 1/5 - 1/10
    assert np.mean(mean_reward[-50:]) > 0.95


def test_the_actor_critic_learning_rate_warms_up_linearly_and_the_vae_rate_does_not():
    config = TrainConfig(env='speaker_listener', method='liom', seed=0, a2c_warmup_steps=100)
    spec = builtin_environment('speaker_listener')
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 4, 0), learner.model, method('liom'))
    actor.reset(0)
    collector = RolloutCollector(actor, config.rollout_length)  # 5 steps x 4 copies = 20 per update
    rates = []
    for _ in range(6):
        learner.update(collector.collect())
        rates.append(list(learner.optimizer.learning_rates))
    a2c = [rate[0] / config.a2c_learning_rate for rate in rates]
    np.testing.assert_allclose(a2c, [0.2, 0.4, 0.6, 0.8, 1.0, 1.0])
    assert all(rate[1] == config.vae_learning_rate for rate in rates)
    assert learner.optimizer.steps_taken(0) == 6


@pytest.mark.parametrize('separate', [False, True])
def test_the_vae_groups_take_their_own_beta1_and_the_actor_critic_keeps_torchs(separate):
    config = TrainConfig(
        env='speaker_listener', method='liom', seed=0, vae_adam_beta1=0.5, separate_vae_clipping=separate
    )
    spec = builtin_environment('speaker_listener')
    learner = build_learner(config, spec, spec.spaces())
    actor = ArenaActor(build_arena(config, spec, 4, 0), learner.model, method('liom'))
    actor.reset(0)
    learner.update(RolloutCollector(actor, config.rollout_length).collect())
    optimizer = learner.optimizer
    assert [group.beta1 for group in optimizer.groups] == [0.9, *([0.5] * (2 if separate else 1))]
    for index, flat in enumerate(optimizer.flat):
        state = optimizer.state[index]
        assert state is not None
        assert flat.grad is not None
        # After Adam's first step the running mean is (1 - beta1) times the (clipped) gradient.
        torch.testing.assert_close(state.exp_avg, (1.0 - optimizer.groups[index].beta1) * flat.grad)


@pytest.mark.parametrize('recorded', [True, False])
def test_each_stored_step_starts_from_the_state_the_encoder_had_before_it(recorded):
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom', vae_replay_steps=8)
    encoder = learner.model.encoder
    assert encoder is not None
    assert chunk.initial_state is not None
    assert chunk.acting is not None
    if not recorded:  # recomputed, from any state and with an episode starting inside the chunk
        generator = torch.Generator().manual_seed(1)
        start = chunk.episode_start.clone()
        start[2, 1] = True
        chunk = replace(
            chunk,
            episode_start=start,
            initial_state=EncoderState(
                torch.randn(chunk.initial_state.hidden.shape, generator=generator),
                torch.randn(chunk.initial_state.cell.shape, generator=generator),
            ),
            acting=None,
        )
    assert learner.replay_steps(chunk) is None  # nothing earlier to draw from yet
    stored = learner.step_history.stored()  # this chunk's steps alone
    stepped = encoder.gaussian_parameters(
        encoder.recur(stored.encoder_input, EncoderState(stored.hidden, stored.cell)).hidden
    )
    embedding = learner.embed(chunk)
    assert embedding is not None
    steps, copies = chunk.action.shape[:2]
    torch.testing.assert_close(stepped.mean, embedding.mean[:steps].reshape(steps * copies, -1))
    torch.testing.assert_close(
        stepped.log_variance, embedding.log_variance[:steps].reshape(steps * copies, -1)
    )


def test_replayed_steps_are_drawn_from_earlier_chunks_only():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom', vae_replay_steps=16)
    assert chunk.encoder_input is not None
    learner.replay_steps(chunk)
    earlier = learner.step_history.stored().encoder_input.clone()
    drawn = learner.replay_steps(replace(chunk, encoder_input=chunk.encoder_input + 1.0))
    assert drawn is not None
    assert drawn.encoder_input.shape[0] == 16
    assert len(learner.step_history) == 2
    assert (drawn.encoder_input[:, None, :] == earlier[None]).all(dim=-1).any(dim=-1).all()


def test_the_replayed_steps_targets_reach_the_encoder_and_the_decoder():
    learner, chunk = _learner_and_chunk('speaker_listener', 'liom', vae_replay_steps=8)
    encoder, decoder = learner.model.encoder, learner.decoder
    assert encoder is not None
    assert decoder is not None
    learner.replay_steps(chunk)
    replayed = learner.replay_steps(chunk)
    assert replayed is not None
    noise = learner.draw_noise(chunk.action.shape[0] * chunk.action.shape[1] + 8)

    def gradients(steps: ReplayedSteps) -> list[torch.Tensor]:
        learner.optimizer.zero_grad()
        total, _ = learner.loss(chunk, noise, None, None, steps)
        total.backward()
        return [p.grad.clone() for p in [*encoder.parameters(), *decoder.parameters()] if p.grad is not None]

    moved = replayed._replace(opponent_observation=replayed.opponent_observation + 1.0)
    before, after = gradients(replayed), gradients(moved)
    encoder_count = len(list(encoder.parameters()))
    assert any(
        not torch.equal(b, a) for b, a in zip(before[:encoder_count], after[:encoder_count], strict=True)
    )
    assert any(
        not torch.equal(b, a) for b, a in zip(before[encoder_count:], after[encoder_count:], strict=True)
    )
