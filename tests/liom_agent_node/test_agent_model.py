"""The execution model: its configuration, its checkpoint, and the detached RL path to the encoder."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
import torch
from tests.model_configs import liom_config

from liom_agent_node.agent_model import (
    EXECUTION_CHECKPOINT,
    AgentModel,
    AgentModelConfig,
    AgentStep,
    load_execution_checkpoint,
    load_weights,
    model_weights,
    save_execution_checkpoint,
)
from liom_agent_node.encoder import OpponentEncoder
from liom_agent_node.local_inputs import LocalInputs
from liom_msgs_py.archive import ArchiveError, read_archive, write_archive


def nom_config(observation_dim: int = 13, action_sizes: tuple[int, ...] = (5, 5)) -> AgentModelConfig:
    return AgentModelConfig(
        environment='double_speaker_listener',
        method='nom',
        observation_dim=observation_dim,
        action_sizes=action_sizes,
        latent_dim=0,
        encoder_input_dim=0,
        lstm_size=64,
        hidden_size=32,
    )


def fiom_config() -> AgentModelConfig:
    # Full-information opponent model: the encoder reads the opponent, so local_inputs is None.
    return AgentModelConfig(
        environment='speaker_listener',
        method='fiom',
        observation_dim=13,
        action_sizes=(5,),
        latent_dim=8,
        encoder_input_dim=30,
        local_inputs=None,
    )


def run_steps(model: AgentModel, steps: int = 3, batch: int = 4, seed: int = 1) -> list[AgentStep]:
    """A few acting steps on fixed random inputs, carrying the encoder state."""
    config = model.config
    generator = torch.Generator().manual_seed(seed)
    state = model.initial_state(batch)
    out = []
    with torch.no_grad():
        for _ in range(steps):
            observation = torch.randn(batch, config.observation_dim, generator=generator)
            encoder_input = (
                torch.randn(batch, config.encoder_input_dim, generator=generator)
                if config.has_encoder
                else None
            )
            step = model(encoder_input, observation, state)
            state = step.state
            out.append(step)
    return out


def assert_steps_identical(left: list[AgentStep], right: list[AgentStep]) -> None:
    for a, b in zip(left, right, strict=True):
        assert torch.equal(a.distribution.logits, b.distribution.logits)
        assert torch.equal(a.value, b.value)
        if a.embedding is None:
            assert b.embedding is None
            assert a.state is None
            assert b.state is None
        else:
            assert b.embedding is not None
            assert a.state is not None
            assert b.state is not None
            assert torch.equal(a.embedding.mean, b.embedding.mean)
            assert torch.equal(a.embedding.log_variance, b.embedding.log_variance)
            assert torch.equal(a.state.hidden, b.state.hidden)
            assert torch.equal(a.state.cell, b.state.cell)


@pytest.mark.parametrize(
    'config',
    [liom_config(), liom_config(action_sizes=(5, 5), local_inputs=LocalInputs(action=False)), nom_config()],
    ids=['liom', 'liom-no-action-multidiscrete', 'nom'],
)
def test_execution_checkpoint_round_trip_is_bit_identical(tmp_path, config):
    torch.manual_seed(0)
    model = AgentModel(config)
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, model)
    loaded = load_execution_checkpoint(path)
    assert loaded.config == config
    assert (loaded.encoder is None) == (config.latent_dim == 0)
    original = model_weights(model)
    restored = model_weights(loaded)
    assert list(restored) == list(original)
    for name, array in original.items():
        assert restored[name].dtype == array.dtype == np.float32, name
        assert np.array_equal(restored[name], array), name
    assert_steps_identical(run_steps(model), run_steps(loaded))


def test_loaded_model_is_not_the_fresh_initialisation(tmp_path):
    # Guards the round trip test: two fresh models differ, so equality there comes from loading.
    torch.manual_seed(0)
    model = AgentModel(liom_config())
    save_execution_checkpoint(tmp_path / 'agent.npz', model)
    torch.manual_seed(1)
    other = AgentModel(liom_config())
    assert not torch.equal(run_steps(model)[-1].value, run_steps(other)[-1].value)
    assert torch.equal(
        run_steps(load_execution_checkpoint(tmp_path / 'agent.npz'))[-1].value, run_steps(model)[-1].value
    )


def test_execution_checkpoint_holds_the_configuration(tmp_path):
    model = AgentModel(liom_config())
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, model)
    arrays, metadata = read_archive(path, EXECUTION_CHECKPOINT)
    assert AgentModelConfig.from_json(metadata['config']) == model.config
    assert set(arrays) == set(model.state_dict())


def test_loading_into_a_model_of_another_size_names_the_tensor_and_both_shapes(tmp_path):
    saved = AgentModel(liom_config(observation_dim=13))
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, saved)
    expect = liom_config(observation_dim=18)
    have = tuple(saved.state_dict()['encoder.lstm.weight_ih_l0'].shape)
    need = tuple(AgentModel(expect).state_dict()['encoder.lstm.weight_ih_l0'].shape)
    assert have == (512, 19)
    assert need == (512, 24)
    with pytest.raises(ArchiveError) as caught:
        load_execution_checkpoint(path, expect=expect)
    message = str(caught.value)
    assert 'encoder.lstm.weight_ih_l0' in message
    assert str(have) in message
    assert str(need) in message
    assert message.index(str(have)) < message.index(str(need))  # checkpoint shape, then model shape


def test_loading_with_the_same_shapes_but_another_configuration_is_refused(tmp_path):
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, AgentModel(liom_config()))
    with pytest.raises(ArchiveError, match='differs from the expected'):
        load_execution_checkpoint(path, expect=liom_config(environment='other_arena'))


def test_loading_with_the_expected_configuration_works(tmp_path):
    torch.manual_seed(0)
    model = AgentModel(liom_config())
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, model)
    assert_steps_identical(run_steps(model), run_steps(load_execution_checkpoint(path, expect=liom_config())))


def test_loading_a_model_without_encoder_into_one_with_encoder_lists_missing_tensors(tmp_path):
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, AgentModel(nom_config(action_sizes=(5,))))
    with pytest.raises(ArchiveError, match=r"missing \['encoder\.gaussian\.bias'"):
        load_execution_checkpoint(path, expect=liom_config())


def test_load_weights_reports_unexpected_tensors():
    model = AgentModel(nom_config())
    weights = model_weights(model)
    weights['encoder.extra'] = np.zeros(3, np.float32)
    with pytest.raises(ArchiveError, match=r"src: .*missing \[\], unexpected \['encoder\.extra'\]"):
        load_weights(model, weights, 'src')


def test_load_weights_changes_nothing_when_a_shape_is_wrong():
    torch.manual_seed(0)
    model = AgentModel(liom_config())
    before = model_weights(model)
    weights = {name: array + 1 for name, array in before.items()}
    weights['policy.head.bias'] = np.zeros(3, np.float32)
    with pytest.raises(
        ArchiveError, match=re.escape("'policy.head.bias' has shape (3,) in the checkpoint but (6,)")
    ):
        load_weights(model, weights, 'src')
    for name, array in model_weights(model).items():
        assert np.array_equal(array, before[name]), name


def test_model_weights_are_copies():
    model = AgentModel(nom_config())
    weights = model_weights(model)
    weights['policy.head.bias'][:] = 42.0
    assert not torch.any(model.policy.head.bias == 42.0)


def test_fiom_like_model_cannot_be_exported(tmp_path):
    path = tmp_path / 'agent.npz'
    with pytest.raises(ValueError, match='execution'):
        save_execution_checkpoint(path, AgentModel(fiom_config()))
    assert not path.exists()


def test_fiom_like_checkpoint_is_refused_on_loading(tmp_path):
    path = tmp_path / 'agent.npz'
    model = AgentModel(fiom_config())
    write_archive(path, EXECUTION_CHECKPOINT, model_weights(model), {'config': model.config.to_json()})
    with pytest.raises(ArchiveError, match="method 'fiom' is not an execution model"):
        load_execution_checkpoint(path)


def test_checkpoint_of_another_kind_is_refused(tmp_path):
    path = tmp_path / 'agent.npz'
    model = AgentModel(liom_config())
    write_archive(path, 'liom-training', model_weights(model), {'config': model.config.to_json()})
    with pytest.raises(ArchiveError, match='expected'):
        load_execution_checkpoint(path)


def test_checkpoint_with_a_bad_configuration_is_refused(tmp_path):
    path = tmp_path / 'agent.npz'
    model = AgentModel(liom_config())
    config = model.config.to_json()
    del config['latent_dim']
    write_archive(path, EXECUTION_CHECKPOINT, model_weights(model), {'config': config})
    with pytest.raises(ArchiveError, match='bad agent model configuration'):
        load_execution_checkpoint(path)


@pytest.mark.parametrize(
    'config',
    [
        liom_config(),
        liom_config(action_sizes=(5, 5), local_inputs=LocalInputs(reward=False)),
        nom_config(),
        fiom_config(),
    ],
    ids=['liom', 'liom-no-reward', 'nom', 'fiom'],
)
def test_config_json_round_trip(config):
    data = json.loads(json.dumps(config.to_json()))
    restored = AgentModelConfig.from_json(data)
    assert restored == config
    assert isinstance(restored.action_sizes, tuple)
    assert restored.local_inputs == config.local_inputs


@pytest.mark.parametrize(
    'field',
    [field.name for field in dataclasses.fields(AgentModelConfig) if field.name != 'encoder_input_scale'],
)
def test_config_from_json_with_a_missing_field_is_refused(field):
    data = liom_config().to_json()
    del data[field]
    with pytest.raises(ValueError, match=f'bad agent model configuration: KeyError.*{field}'):
        AgentModelConfig.from_json(data)


@pytest.mark.parametrize(
    ('field', 'value'),
    [
        ('observation_dim', 'thirteen'),
        ('action_sizes', 5),
        ('local_inputs', {'colour': True}),
        ('encoder_input_scale', 'ten'),
        ('encoder_input_scale', 0.0),
    ],
)
def test_config_from_json_with_a_bad_field_is_refused(field, value):
    data = liom_config().to_json()
    data[field] = value
    with pytest.raises(ValueError, match='bad agent model configuration'):
        AgentModelConfig.from_json(data)


def test_a_config_stored_before_the_input_scale_existed_reads_as_unscaled():
    data = dataclasses.replace(liom_config(), encoder_input_scale=10.0).to_json()
    assert AgentModelConfig.from_json(data).encoder_input_scale == 10.0
    del data['encoder_input_scale']
    restored = AgentModelConfig.from_json(data)
    assert restored.encoder_input_scale == 1.0
    assert AgentModel(restored).encoder is not None
    assert AgentModel(restored).encoder.input_scale == 1.0  # type: ignore[union-attr]


def test_config_knows_whether_it_has_an_encoder():
    assert liom_config().has_encoder
    assert not nom_config().has_encoder
    assert isinstance(AgentModel(liom_config()).encoder, OpponentEncoder)
    assert AgentModel(nom_config()).encoder is None
    assert AgentModel(nom_config()).initial_state(3) is None


def test_model_with_encoder_needs_its_input_and_state():
    model = AgentModel(liom_config())
    observation = torch.zeros(2, 13)
    with pytest.raises(ValueError, match='per-step input and state'):
        model(None, observation, model.initial_state(2))
    with pytest.raises(ValueError, match='per-step input and state'):
        model(torch.zeros(2, 19), observation, None)


def test_rl_loss_does_not_reach_the_encoder():
    torch.manual_seed(0)
    config = liom_config(action_sizes=(5, 5))
    model = AgentModel(config)
    batch = 8
    state = model.initial_state(batch)
    loss = torch.zeros(())
    for _ in range(2):
        step = model(
            torch.randn(batch, config.encoder_input_dim), torch.randn(batch, config.observation_dim), state
        )
        assert step.embedding is not None
        # The encoder output is part of an autograd graph: only the detach can stop the gradient.
        assert step.embedding.mean.requires_grad
        action = torch.stack([torch.randint(0, size, (batch,)) for size in config.action_sizes], dim=-1)
        advantage = torch.randn(batch)
        returns = torch.randn(batch)
        loss = (
            loss
            - (step.distribution.log_prob(action) * advantage).mean()
            + 0.5 * (step.value - returns).pow(2).mean()
            - 0.01 * step.distribution.entropy().mean()
        )
        state = step.state
    loss.backward()
    assert model.encoder is not None
    for name, parameter in model.encoder.named_parameters():
        assert parameter.grad is None or not parameter.grad.any(), name
    for name, parameter in model.policy.named_parameters():
        assert parameter.grad is not None, name
        assert parameter.grad.any(), name
    # The latent columns of the policy's first layer learn too: mu(z) is an input, not a constant zero.
    first = dict(model.policy.named_parameters())['trunk.0.weight'].grad
    assert first is not None
    assert first[:, config.observation_dim :].any()
