"""Acting in an arena: recurrent state reset at episode starts, and the chunk the learner recomputes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from liom_env_node.environments import builtin_environment
from liom_trainer.config import TrainConfig
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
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

    def recording_step():
        acted = original_step()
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
