"""Execution-model configurations the tests build models from (one definition for every test module)."""

from __future__ import annotations

from liom_agent_node.agent_model import AgentModelConfig
from liom_agent_node.local_inputs import LocalInputs


def liom_config(
    observation_dim: int = 13,
    action_sizes: tuple[int, ...] = (5,),
    local_inputs: LocalInputs | None = None,
    environment: str = 'speaker_listener',
) -> AgentModelConfig:
    """A small-latent LIOM model (latent 8, the default widths)."""
    local = LocalInputs() if local_inputs is None else local_inputs
    return AgentModelConfig(
        environment=environment,
        method='liom',
        observation_dim=observation_dim,
        action_sizes=action_sizes,
        latent_dim=8,
        encoder_input_dim=local.dim(observation_dim, action_sizes),
        local_inputs=local,
    )
