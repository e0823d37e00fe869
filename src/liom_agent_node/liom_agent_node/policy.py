"""The controlled agent's actor-critic on [o1,t, mu(z_t)] (or o1,t alone without an opponent model).

Paper Appendix D: actor and critic share every hidden layer (two of 128, ReLU); the last layer
gives the action logits and the state value in one matrix product.
"""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor, nn

from liom_agent_node.distributions import MultiCategorical

__all__ = ['ActorCritic', 'PolicyOutput']


class PolicyOutput(NamedTuple):
    """What the actor-critic says for a batch of inputs."""

    distribution: MultiCategorical
    """pi_theta(a1 | o1, mu(z))."""
    value: Tensor
    """V_phi(o1, mu(z)), shape (...)."""


class ActorCritic(nn.Module):
    """Shared 2x128 ReLU trunk, then one layer for the logits of every action component and the value."""

    def __init__(self, input_dim: int, action_sizes: tuple[int, ...], hidden_size: int = 128) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.action_sizes = action_sizes
        self.trunk = nn.Sequential(
            nn.Linear(input_dim, hidden_size),
            nn.ReLU(),
            nn.Linear(hidden_size, hidden_size),
            nn.ReLU(),
        )
        self.head = nn.Linear(hidden_size, sum(action_sizes) + 1)

    def logits_and_value(self, policy_input: Tensor) -> tuple[Tensor, Tensor]:
        """Concatenated action logits (..., sum(action_sizes)) and value (...)."""
        logits, value = self.head(self.trunk(policy_input)).split([self.head.out_features - 1, 1], dim=-1)
        return logits, value.squeeze(-1)

    def forward(self, policy_input: Tensor) -> PolicyOutput:
        """Distribution and value for ``policy_input`` (..., input_dim)."""
        logits, value = self.logits_and_value(policy_input)
        return PolicyOutput(MultiCategorical(logits, self.action_sizes), value)
