"""NumPy acting: the same step as the torch model, on live views of its weights; Gumbel-max sampling."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from numpy.typing import NDArray
from tests.model_configs import liom_config

from liom_agent_node.agent_model import AgentModel, AgentModelConfig, load_weights, model_weights
from liom_agent_node.distributions import MultiCategorical
from liom_agent_node.inference import ActingOutput, NumpyActing, one_hot_codes
from liom_msgs_py.actions import sample_actions

Array = NDArray[np.float32]


CONFIGS = {
    'liom-discrete': liom_config(11, (5,)),
    'liom-multidiscrete': liom_config(13, (5, 5)),
    'liom-input-scale': replace(liom_config(11, (5,)), encoder_input_scale=10.0),
    'nom': AgentModelConfig(
        environment='double_speaker_listener',
        method='nom',
        observation_dim=13,
        action_sizes=(5, 5),
        latent_dim=0,
        encoder_input_dim=0,
    ),
}


def torch_step(
    model: AgentModel, encoder_input: Array | None, observation: Array, state: tuple[Array, Array] | None
) -> ActingOutput:
    """The torch forward, in NumpyActing's output form."""
    with torch.no_grad():
        step = model(
            None if encoder_input is None else torch.from_numpy(encoder_input),
            torch.from_numpy(observation),
            None if state is None else (torch.from_numpy(state[0]), torch.from_numpy(state[1])),
        )
    embedding, new_state = step.embedding, step.state
    return ActingOutput(
        step.distribution.logits.numpy(),
        step.value.numpy(),
        None if embedding is None else embedding.mean.numpy(),
        None if embedding is None else embedding.log_variance.numpy(),
        None if new_state is None else new_state.hidden.numpy(),
        None if new_state is None else new_state.cell.numpy(),
    )


def assert_outputs_close(numpy_out: ActingOutput, torch_out: ActingOutput) -> None:
    for name in ActingOutput._fields[:-1]:  # all but the optional trace
        left, right = getattr(numpy_out, name), getattr(torch_out, name)
        if right is None:
            assert left is None, name
        else:
            assert left is not None, name
            assert left.shape == right.shape, name
            np.testing.assert_allclose(left, right, atol=1e-5, rtol=1e-5, err_msg=name)


def compare_steps(
    model: AgentModel, acting: NumpyActing, steps: int = 3, batch: int = 10, seed: int = 0
) -> None:
    """Run both implementations side by side, each carrying its own state, and compare every step."""
    config = model.config
    rng = np.random.default_rng(seed)
    numpy_state = acting.initial_state(batch)
    torch_state = numpy_state
    for _ in range(steps):
        observation = rng.normal(size=(batch, config.observation_dim)).astype(np.float32)
        encoder_input = (
            rng.normal(size=(batch, config.encoder_input_dim)).astype(np.float32)
            if config.has_encoder
            else None
        )
        numpy_out = acting.step(encoder_input, observation, numpy_state)
        torch_out = torch_step(model, encoder_input, observation, torch_state)
        assert_outputs_close(numpy_out, torch_out)
        assert numpy_out.logits.dtype == np.float32
        assert numpy_out.logits.shape == (batch, sum(config.action_sizes))
        assert numpy_out.value.shape == (batch,)
        if config.has_encoder:
            assert numpy_out.hidden is not None
            assert numpy_out.cell is not None
            assert torch_out.hidden is not None
            assert torch_out.cell is not None
            numpy_state = (numpy_out.hidden, numpy_out.cell)
            torch_state = (torch_out.hidden, torch_out.cell)


@pytest.mark.parametrize('name', list(CONFIGS))
def test_numpy_acting_equals_the_torch_forward(name):
    torch.manual_seed(0)
    model = AgentModel(CONFIGS[name])
    compare_steps(model, NumpyActing(model))


def test_numpy_acting_handles_saturated_gates():
    # Large inputs drive the LSTM gates far into the sigmoid's tails, where 1 / (1 + exp(-x)) overflows.
    torch.manual_seed(0)
    model = AgentModel(CONFIGS['liom-discrete'])
    acting = NumpyActing(model)
    rng = np.random.default_rng(3)
    encoder_input = (200.0 * rng.normal(size=(4, 17))).astype(np.float32)
    observation = rng.normal(size=(4, 11)).astype(np.float32)
    state = acting.initial_state(4)
    with np.errstate(all='raise'):
        numpy_out = acting.step(encoder_input, observation, state)
    assert_outputs_close(numpy_out, torch_step(model, encoder_input, observation, state))


@pytest.mark.parametrize('name', list(CONFIGS))
def test_numpy_acting_sees_in_place_parameter_changes(name):
    torch.manual_seed(0)
    model = AgentModel(CONFIGS[name])
    acting = NumpyActing(model)
    rng = np.random.default_rng(1)
    config = model.config
    observation = rng.normal(size=(5, config.observation_dim)).astype(np.float32)
    encoder_input = (
        rng.normal(size=(5, config.encoder_input_dim)).astype(np.float32) if config.has_encoder else None
    )
    state = acting.initial_state(5)
    before = acting.step(encoder_input, observation, state)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.1)
    after = acting.step(encoder_input, observation, state)
    assert not np.allclose(before.logits, after.logits, atol=1e-3)
    assert_outputs_close(after, torch_step(model, encoder_input, observation, state))
    compare_steps(model, acting)


def test_numpy_acting_sees_an_optimiser_step_and_loaded_weights():
    torch.manual_seed(0)
    model = AgentModel(CONFIGS['liom-multidiscrete'])
    acting = NumpyActing(model)
    optimiser = torch.optim.Adam(model.parameters(), lr=0.05)
    state = model.initial_state(6)
    step = model(torch.randn(6, 24), torch.randn(6, 13), state)
    (step.value.pow(2).mean() - step.distribution.entropy().mean()).backward()
    optimiser.step()
    compare_steps(model, acting, seed=4)
    torch.manual_seed(1)
    load_weights(model, model_weights(AgentModel(CONFIGS['liom-multidiscrete'])), 'other')
    compare_steps(model, acting, seed=5)


def test_numpy_acting_with_encoder_needs_its_input_and_state():
    acting = NumpyActing(AgentModel(CONFIGS['liom-discrete']))
    observation = np.zeros((2, 11), np.float32)
    with pytest.raises(ValueError, match='per-step input and state'):
        acting.step(None, observation, acting.initial_state(2))
    with pytest.raises(ValueError, match='per-step input and state'):
        acting.step(np.zeros((2, 17), np.float32), observation, None)


def test_numpy_acting_without_encoder_has_no_state():
    acting = NumpyActing(AgentModel(CONFIGS['nom']))
    assert acting.initial_state(3) is None
    state = NumpyActing(AgentModel(CONFIGS['liom-discrete'])).initial_state(3)
    assert state is not None
    assert state[0].shape == state[1].shape == (3, 128)
    assert state[0].dtype == np.float32
    assert not state[0].any()
    assert not state[1].any()


@pytest.mark.parametrize('sizes', [(5,), (3, 4), (5, 5), (2, 3, 4)])
def test_sample_actions_without_noise_is_the_mode(sizes):
    logits = np.random.default_rng(2).normal(size=(8, sum(sizes))).astype(np.float32)
    actions = sample_actions(logits, np.zeros_like(logits), sizes)
    mode = MultiCategorical(torch.from_numpy(logits), sizes).mode().numpy()
    np.testing.assert_array_equal(actions, mode)


def test_one_hot_codes_set_one_entry_per_component_at_its_offset():
    sizes = (5, 5)
    action = np.array([[0, 4], [3, 3], [4, 0], [2, 1]], np.int64)
    code = one_hot_codes(action, sizes)
    assert code.dtype == np.float32
    assert code.shape == (4, 10)
    np.testing.assert_array_equal(code[:, :5].sum(axis=1), 1.0)
    np.testing.assert_array_equal(code[:, 5:].sum(axis=1), 1.0)
    np.testing.assert_array_equal(code[:, :5].argmax(axis=1), action[:, 0])
    np.testing.assert_array_equal(code[:, 5:].argmax(axis=1), action[:, 1])
    expected = np.concatenate(
        [np.eye(5, dtype=np.float32)[action[:, 0]], np.eye(5, dtype=np.float32)[action[:, 1]]], 1
    )
    np.testing.assert_array_equal(code, expected)


def test_one_hot_codes_of_uneven_components():
    code = one_hot_codes(np.array([[1, 0, 3]], np.int64), (2, 3, 4))
    np.testing.assert_array_equal(code, [[0, 1, 1, 0, 0, 0, 0, 0, 1]])
