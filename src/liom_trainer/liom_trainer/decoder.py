"""The decoder p_u(o-1 | z) and p_u(a-1 | o-1, z): used in training only, never exported.

Paper §4 eq. (7) and Appendix D: two feed-forward nets with two hidden ReLU layers of 128; the
action net reads the opponent's (true) observation together with z and ends in one categorical
per action component; the observation net's output is the mean of a unit-variance Gaussian.
The authors' foraging code (``lb_foraging/models.py``, ``Decoder``) has the action net read z
alone, p_u(a-1 | z) (``reads_observation=False``): z must then carry everything the opponent's
action depends on instead of leaving its observation to the action net.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from liom_agent_node.distributions import MultiCategorical

__all__ = ['OpponentDecoder']


def _mlp(input_dim: int, output_dim: int, hidden_size: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(input_dim, hidden_size),
        nn.ReLU(),
        nn.Linear(hidden_size, hidden_size),
        nn.ReLU(),
        nn.Linear(hidden_size, output_dim),
    )


class OpponentDecoder(nn.Module):
    """Reconstructs the opponent's observation and action from a latent sample."""

    def __init__(
        self,
        latent_dim: int,
        opponent_observation_dim: int,
        opponent_action_sizes: tuple[int, ...],
        hidden_size: int = 128,
        reads_observation: bool = True,
    ) -> None:
        super().__init__()
        self.opponent_observation_dim = opponent_observation_dim
        self.opponent_action_sizes = opponent_action_sizes
        self.reads_observation = reads_observation
        """The action net reads [o-1, z] (eq. 7); else z alone."""
        self.observation_net = _mlp(latent_dim, opponent_observation_dim, hidden_size)
        action_input = opponent_observation_dim + latent_dim if reads_observation else latent_dim
        self.action_net = _mlp(action_input, sum(opponent_action_sizes), hidden_size)

    def observation(self, z: Tensor) -> Tensor:
        """Mean of p_u(o-1 | z)."""
        mean: Tensor = self.observation_net(z)
        return mean

    def action(self, opponent_observation: Tensor, z: Tensor) -> MultiCategorical:
        """p_u(a-1 | o-1, z), or p_u(a-1 | z) when the decoder does not read the observation."""
        net_input = torch.cat([opponent_observation, z], dim=-1) if self.reads_observation else z
        logits = self.action_net(net_input)
        return MultiCategorical(logits, self.opponent_action_sizes)
