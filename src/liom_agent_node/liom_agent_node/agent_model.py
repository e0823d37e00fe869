"""Encoder + policy: everything the controlled agent runs at execution time, and its checkpoint.

The exported execution checkpoint holds this model's weights and its :class:`AgentModelConfig`,
nothing of the decoder or the optimiser. Only models whose encoder reads local information
(LIOM and its input ablations) or that have no encoder (NOM) are execution models: this package
has no way to feed an encoder anything but the agent's own observation, action and reward.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from liom_agent_node.distributions import MultiCategorical
from liom_agent_node.encoder import EncoderOutput, EncoderState, OpponentEncoder
from liom_agent_node.local_inputs import LocalInputs
from liom_agent_node.policy import ActorCritic
from liom_msgs_py.archive import ArchiveError, read_archive, write_archive

__all__ = [
    'EXECUTION_CHECKPOINT',
    'AgentModel',
    'AgentModelConfig',
    'AgentStep',
    'load_execution_checkpoint',
    'load_weights',
    'model_weights',
    'save_execution_checkpoint',
]

EXECUTION_CHECKPOINT = 'liom-execution'
"""Archive kind of an exported execution checkpoint."""


@dataclass(frozen=True)
class AgentModelConfig:
    """Shapes of an execution model; stored in its checkpoint."""

    environment: str
    """Environment the model was trained on."""
    method: str
    """Learner that trained it (``liom``, ``nom``, an ablation, ...)."""
    observation_dim: int
    """Width of o1,t."""
    action_sizes: tuple[int, ...]
    """Categories of each action component of a1,t."""
    latent_dim: int
    """Width of z; 0 means no opponent model (NOM)."""
    encoder_input_dim: int
    """Width of the encoder's per-step input (0 without an encoder)."""
    lstm_size: int = 128
    """Encoder LSTM width."""
    hidden_size: int = 128
    """Width of the encoder's linear layer and of the policy's hidden layers."""
    local_inputs: LocalInputs | None = None
    """Which local history the encoder reads; ``None`` when the encoder is not an execution encoder."""
    encoder_input_scale: float = 1.0
    """The encoder multiplies its per-step input by this before the LSTM."""

    @property
    def has_encoder(self) -> bool:
        """Whether the model has an opponent model."""
        return self.latent_dim > 0

    def to_json(self) -> dict[str, Any]:
        """JSON form, for checkpoints."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> AgentModelConfig:
        """Inverse of :meth:`to_json`.

        Raises:
            ValueError: A field is missing or of the wrong kind.
        """
        try:
            local = data['local_inputs']
            return cls(
                environment=str(data['environment']),
                method=str(data['method']),
                observation_dim=int(data['observation_dim']),
                action_sizes=tuple(int(size) for size in data['action_sizes']),
                latent_dim=int(data['latent_dim']),
                encoder_input_dim=int(data['encoder_input_dim']),
                lstm_size=int(data['lstm_size']),
                hidden_size=int(data['hidden_size']),
                local_inputs=None if local is None else LocalInputs(**local),
                # Checkpoints written before the field existed ran with an unscaled input.
                encoder_input_scale=float(data.get('encoder_input_scale', 1.0)),
            )
        except (KeyError, TypeError, ValueError) as error:
            msg = f'bad agent model configuration: {error!r}'
            raise ValueError(msg) from error

    def __post_init__(self) -> None:
        if not self.encoder_input_scale > 0:
            msg = f'encoder_input_scale must be positive, got {self.encoder_input_scale}'
            raise ValueError(msg)


class AgentStep(NamedTuple):
    """One acting step of the model."""

    distribution: MultiCategorical
    """pi(a1,t | o1,t, mu(z_t))."""
    value: Tensor
    """V(o1,t, mu(z_t))."""
    embedding: EncoderOutput | None
    """q(z_t | history); ``None`` without an opponent model."""
    state: EncoderState | None
    """Encoder state to carry to t+1."""


class AgentModel(nn.Module):
    """The opponent encoder (if any) and the actor-critic that reads its mean."""

    def __init__(self, config: AgentModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = (
            OpponentEncoder(
                config.encoder_input_dim,
                config.latent_dim,
                config.lstm_size,
                config.hidden_size,
                config.encoder_input_scale,
            )
            if config.has_encoder
            else None
        )
        self.policy = ActorCritic(
            config.observation_dim + config.latent_dim, config.action_sizes, config.hidden_size
        )
        self.revision = 0
        """Counts changes of the weights (see :meth:`weights_changed`)."""

    def weights_changed(self) -> None:
        """Record that the weights were changed in place.

        :func:`load_weights` and the trainer's update call this, so that anything computed with
        the previous weights (a trainer's recorded acting pass) can tell it is stale.
        """
        self.revision += 1

    def initial_state(self, batch: int) -> EncoderState | None:
        """Encoder state at an episode start."""
        return None if self.encoder is None else self.encoder.initial_state(batch)

    def policy_input(self, observation: Tensor, embedding: EncoderOutput | None) -> Tensor:
        """[o1, mu(z)] with mu detached: no RL gradient reaches the encoder (paper §4)."""
        if embedding is None:
            return observation
        return torch.cat([observation, embedding.mean.detach()], dim=-1)

    def forward(
        self, encoder_input: Tensor | None, observation: Tensor, state: EncoderState | None
    ) -> AgentStep:
        """One step for a batch: encoder update, then the policy on [o1,t, mu(z_t)]."""
        embedding = None
        if self.encoder is not None:
            if encoder_input is None or state is None:
                msg = 'a model with an opponent encoder needs its per-step input and state'
                raise ValueError(msg)
            embedding, state = self.encoder(encoder_input, state)
        out = self.policy(self.policy_input(observation, embedding))
        return AgentStep(out.distribution, out.value, embedding, state)


def model_weights(module: nn.Module) -> dict[str, NDArray[np.float32]]:
    """A module's parameters and buffers as named float32 arrays (copies)."""
    return {name: tensor.detach().cpu().numpy().copy() for name, tensor in module.state_dict().items()}


def load_weights(module: nn.Module, weights: Mapping[str, NDArray[Any]], source: str) -> None:
    """Load named arrays into ``module`` after checking that names and shapes match exactly.

    Raises:
        ArchiveError: A tensor is missing or extra, or its shape differs; the message names the
            tensor and both shapes.
    """
    expected = module.state_dict()
    missing = sorted(set(expected) - set(weights))
    extra = sorted(set(weights) - set(expected))
    if missing or extra:
        msg = f'{source}: tensors do not match this model (missing {missing}, unexpected {extra})'
        raise ArchiveError(msg)
    for name, tensor in expected.items():
        shape = tuple(weights[name].shape)
        if shape != tuple(tensor.shape):
            msg = (
                f'{source}: tensor {name!r} has shape {shape} in the checkpoint but '
                f'{tuple(tensor.shape)} in this model'
            )
            raise ArchiveError(msg)
    with torch.no_grad():
        for name, tensor in expected.items():
            tensor.copy_(torch.from_numpy(np.asarray(weights[name], dtype=np.float32)))
    if isinstance(module, AgentModel):
        module.weights_changed()


def save_execution_checkpoint(path: Path, model: AgentModel) -> None:
    """Export encoder + policy + configuration, atomically.

    Raises:
        ValueError: The model's encoder does not read local information only.
    """
    if model.config.has_encoder and model.config.local_inputs is None:
        msg = (
            f'method {model.config.method!r} reads the opponent at execution time: it has no '
            'execution checkpoint for the agent node'
        )
        raise ValueError(msg)
    write_archive(path, EXECUTION_CHECKPOINT, model_weights(model), {'config': model.config.to_json()})


def load_execution_checkpoint(path: Path, expect: AgentModelConfig | None = None) -> AgentModel:
    """Load an exported execution checkpoint.

    Args:
        path: The checkpoint file.
        expect: If given, the configuration the caller needs; shapes must agree with it.

    Raises:
        ArchiveError: The file is missing, damaged, of another kind, or does not fit ``expect``.
    """
    arrays, metadata = read_archive(path, EXECUTION_CHECKPOINT)
    try:
        config = AgentModelConfig.from_json(metadata['config'])
    except (KeyError, ValueError) as error:
        msg = f'{path}: {error}'
        raise ArchiveError(msg) from error
    if config.has_encoder and config.local_inputs is None:
        msg = f'{path}: method {config.method!r} is not an execution model'
        raise ArchiveError(msg)
    model = AgentModel(config if expect is None else expect)
    load_weights(model, arrays, str(path))
    if expect is not None and expect != config:
        msg = f'{path}: configuration {config} differs from the expected {expect}'
        raise ArchiveError(msg)
    return model
