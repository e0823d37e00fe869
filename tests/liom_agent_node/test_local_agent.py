"""Tests of liom_agent_node.local_agent: per-copy memory, episode resets, model-update checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from tests.model_configs import liom_config

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.inference import one_hot_codes
from liom_agent_node.local_agent import LocalAgent, TrainingPace, apply_update, check_update, model_update
from liom_msgs_py.batches import ModelWeights


def _episode(rng: np.random.Generator, steps: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=(steps, 13)).astype(np.float32), rng.normal(size=steps).astype(np.float32)


def torch_means(model: AgentModel, observation, action, reward) -> np.ndarray:
    """mu(z_t) of one episode with torch, from the agent's own actions and rewards."""
    previous_action = np.zeros((len(observation), 5), np.float32)
    previous_action[1:] = one_hot_codes(action[:-1], (5,))
    previous_reward = np.zeros(len(observation), np.float32)
    previous_reward[1:] = reward[1:]  # row t carries r_{t-1}
    assert model.config.local_inputs is not None
    encoder_input = model.config.local_inputs.build(observation, previous_action, previous_reward)
    state = model.initial_state(1)
    means = []
    with torch.no_grad():
        for t in range(len(observation)):
            step = model(
                torch.from_numpy(encoder_input[t : t + 1]), torch.from_numpy(observation[t : t + 1]), state
            )
            state = step.state
            assert step.embedding is not None
            means.append(step.embedding.mean.numpy()[0])
    return np.stack(means)


def test_each_copy_keeps_its_own_history_and_restarts_with_its_episode() -> None:
    torch.manual_seed(0)
    model = AgentModel(liom_config())
    agent = LocalAgent(model, seed=1)
    rng = np.random.default_rng(2)
    # Copy 0 plays one 6-step episode, copy 3 two 3-step ones, interleaved in the same ticks.
    obs0, rew0 = _episode(rng, 6)
    obs3a, rew3a = _episode(rng, 3)
    obs3b, rew3b = _episode(rng, 3)
    obs3, rew3 = np.concatenate([obs3a, obs3b]), np.concatenate([rew3a, rew3b])
    means: dict[int, list[np.ndarray]] = {0: [], 3: []}
    actions: dict[int, list[np.ndarray]] = {0: [], 3: []}
    for t in range(6):
        episode3, step3 = (0, t) if t < 3 else (1, t - 3)
        answer = agent.act(
            np.array([0, 3]),
            np.array([0, episode3]),
            np.array([t, step3]),
            np.stack([obs0[t], obs3[t]]),
            np.array([rew0[t], rew3[t]], np.float32),
        )
        assert answer.mean is not None
        for row, copy in enumerate((0, 3)):
            means[copy].append(answer.mean[row])
            actions[copy].append(answer.action[row])
    np.testing.assert_allclose(
        np.stack(means[0]), torch_means(model, obs0, np.stack(actions[0]), rew0), atol=1e-5
    )
    act3 = np.stack(actions[3])
    np.testing.assert_allclose(np.stack(means[3][:3]), torch_means(model, obs3a, act3[:3], rew3a), atol=1e-5)
    np.testing.assert_allclose(np.stack(means[3][3:]), torch_means(model, obs3b, act3[3:], rew3b), atol=1e-5)


def test_a_skipped_step_starts_the_copy_afresh() -> None:
    torch.manual_seed(0)
    model = AgentModel(liom_config())
    rng = np.random.default_rng(3)
    observation, reward = _episode(rng, 3)
    joined = LocalAgent(model, seed=0)
    joined.act(np.array([0]), np.array([4]), np.array([0]), observation[:1], reward[:1])
    late = joined.act(
        np.array([0]), np.array([4]), np.array([2]), observation[2:3], reward[2:3]
    )  # step 1 missed
    fresh = LocalAgent(model, seed=0).act(
        np.array([0]), np.array([4]), np.array([0]), observation[2:3], reward[2:3]
    )
    assert late.mean is not None
    assert fresh.mean is not None
    np.testing.assert_allclose(late.mean, fresh.mean, atol=1e-6)


def test_actions_are_sampled_from_the_policy() -> None:
    model = AgentModel(liom_config())
    agent = LocalAgent(model, seed=0)
    observation = np.zeros((500, 13), np.float32)
    answer = agent.act(
        np.arange(500),
        np.zeros(500, np.int64),
        np.zeros(500, np.int64),
        observation,
        np.zeros(500, np.float32),
    )
    assert answer.action.shape == (500, 1)
    assert len(np.unique(answer.action)) == 5  # an untrained policy is close to uniform


def test_an_update_of_the_same_model_kind_is_accepted_and_applied() -> None:
    torch.manual_seed(0)
    model = AgentModel(liom_config())
    torch.manual_seed(1)
    trained = AgentModel(liom_config())
    update = model_update(trained, version=3)
    assert check_update(model, 0, update) is None
    apply_update(model, update)
    for name, value in model.state_dict().items():
        torch.testing.assert_close(value, trained.state_dict()[name])


@pytest.mark.parametrize(
    ('change', 'match'),
    [
        (lambda u: dataclasses.replace(u, version=2), 'version 2 is not newer than the current 2'),
        (
            lambda u: dataclasses.replace(u, environment='level_based_foraging'),
            "model of 'level_based_foraging'",
        ),
        (lambda u: dataclasses.replace(u, method='nom'), "it is a 'nom' model"),
        (lambda u: dataclasses.replace(u, config={**u.config, 'hidden_size': 64}), 'configuration'),
        (
            lambda u: dataclasses.replace(
                u, tensors={**u.tensors, 'policy.head.bias': np.zeros(3, np.float32)}
            ),
            'tensor shapes',
        ),
        (lambda u: dataclasses.replace(u, config={'method': 'liom'}), 'bad agent model configuration'),
    ],
)
def test_updates_that_do_not_fit_are_refused_with_the_reason(change, match: str) -> None:
    model = AgentModel(liom_config())
    update = change(model_update(AgentModel(liom_config()), version=3))
    reason = check_update(model, 2, update)
    assert reason is not None
    assert match in reason


def _learned(arenas: tuple[str, ...], rollout_length: int = 5) -> ModelWeights:
    return ModelWeights(
        1, 'speaker_listener', 'liom', {}, trained_arenas=arenas, rollout_length=rollout_length
    )


def _answer_until_held(pace: TrainingPace) -> int:
    answered = 0
    while pace.may_answer():
        pace.answered()
        answered += 1
    return answered


@pytest.mark.parametrize('ticks_ahead', [5, 10])
def test_an_arena_runs_at_most_ticks_ahead_of_what_the_trainer_learned_from(ticks_ahead: int) -> None:
    pace = TrainingPace(ticks_ahead, '/arena_0')
    assert not pace.may_answer()  # not with the loaded checkpoint: the trainer's first model first
    assert pace.learned(_learned(()))
    assert _answer_until_held(pace) == ticks_ahead
    for _ in range(20):  # each update learned from one chunk of this arena frees one chunk's ticks
        assert pace.learned(_learned(('/arena_0',)))
        assert _answer_until_held(pace) == 5
    assert pace.ahead == ticks_ahead


def test_updates_learned_from_other_arenas_do_not_release_a_hold() -> None:
    pace = TrainingPace(5, '/arena_0')
    pace.learned(_learned(()))
    _answer_until_held(pace)
    assert not pace.learned(_learned(('/arena_1', '/arena_1')))
    assert not pace.may_answer()
    assert pace.learned(_learned(('/arena_1', '/arena_0', '/arena_0')))  # two of ours: ten ticks
    assert pace.ahead == 0


def test_a_trainer_ahead_of_this_agent_never_gives_credit_beyond_the_limit() -> None:
    pace = TrainingPace(5, '/arena_0')
    pace.learned(_learned(('/arena_0',) * 4))  # chunks a previous agent of this arena answered
    assert _answer_until_held(pace) == 5
    pace.forgive()  # a hold ran out
    assert _answer_until_held(pace) == 5


def test_without_a_trainer_a_paced_agent_answers_once_waiting_was_given_up() -> None:
    pace = TrainingPace(5, '/arena_0')
    assert not pace.may_answer()
    pace.forgive()
    assert _answer_until_held(pace) == 5


def test_without_pacing_every_tick_is_answered() -> None:
    pace = TrainingPace(0, '/arena_0')
    for _ in range(1000):
        assert pace.may_answer()
        pace.answered()
    with pytest.raises(ValueError, match='ticks_ahead must be >= 0'):
        TrainingPace(-1, '/arena_0')


def _counted(total: int, arenas: tuple[str, ...] = ()) -> ModelWeights:
    return ModelWeights(
        1,
        'speaker_listener',
        'liom',
        {},
        trained_arenas=arenas,
        rollout_length=5,
        learned_chunks={'/arena_0': total, '/arena_1': 3 * total},
    )


def test_an_update_that_never_arrived_is_made_up_for_by_the_next_ones_count() -> None:
    pace = TrainingPace(5, '/arena_0')
    pace.learned(_counted(0))
    assert _answer_until_held(pace) == 5
    # The update that learned from our chunk was replaced on the topic before it reached us; the
    # next one names only another arena, but its count says our chunk was learned from.
    assert pace.learned(_counted(1, ('/arena_1',)))
    assert _answer_until_held(pace) == 5
    assert not pace.learned(_counted(1, ('/arena_1',)))  # nothing new of ours
    assert not pace.may_answer()


def test_a_falling_count_is_another_trainer_whose_own_chunks_count() -> None:
    pace = TrainingPace(10, '/arena_0')
    pace.learned(_counted(40))
    assert _answer_until_held(pace) == 10
    pace.learned(_counted(1, ('/arena_0',)))  # a restarted trainer counts from 0 again
    assert pace.ahead == 5


def test_a_new_trainer_releases_the_hold_and_its_counts_start_from_zero() -> None:
    pace = TrainingPace(5, '/arena_0')
    pace.learned(_counted(40))
    assert _answer_until_held(pace) == 5
    pace.new_trainer()  # its first update learned nothing: the old trainer's ticks are not owed
    assert not pace.learned(_counted(0))
    assert _answer_until_held(pace) == 5
    assert pace.learned(_counted(1))  # its count rises from zero: one of our chunks
    assert pace.ahead == 0
