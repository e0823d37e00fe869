"""Categorical distributions over (multi-)discrete actions, from one tensor of concatenated logits.

A Discrete(n) action has one component of size n; a MultiDiscrete([n1, n2]) action (double
speaker-listener's movement and message) has one categorical per component, independent given
the logits. Log-probabilities and entropies are summed over components.
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

__all__ = ['MultiCategorical']


class MultiCategorical:
    """Independent categoricals, one per action component, over concatenated logits."""

    def __init__(self, logits: Tensor, sizes: tuple[int, ...]) -> None:
        if logits.shape[-1] != sum(sizes):
            msg = f'logits have {logits.shape[-1]} entries, action components {sizes} need {sum(sizes)}'
            raise ValueError(msg)
        self.sizes = sizes
        self.logits = logits

    @functools.cached_property
    def log_probs(self) -> list[Tensor]:
        """Normalised log-probabilities of each component, computed on first use only."""
        return [chunk.log_softmax(-1) for chunk in self.logits.split(self.sizes, dim=-1)]

    def mode(self) -> Tensor:
        """The most likely action per row, shape (..., components)."""
        if len(self.sizes) == 1:
            return self.logits.argmax(-1, keepdim=True)
        return torch.stack([chunk.argmax(-1) for chunk in self.logits.split(self.sizes, dim=-1)], dim=-1)

    def log_prob(self, action: Tensor) -> Tensor:
        """Log-probability of ``action`` (..., components), summed over components."""
        total = self.log_probs[0].gather(-1, action[..., :1]).squeeze(-1)
        for k in range(1, len(self.sizes)):
            total = total + self.log_probs[k].gather(-1, action[..., k : k + 1]).squeeze(-1)
        return total

    def entropy(self) -> Tensor:
        """Entropy summed over components."""
        total = -(self.log_probs[0].exp() * self.log_probs[0]).sum(-1)
        for log_p in self.log_probs[1:]:
            total = total - (log_p.exp() * log_p).sum(-1)
        return total
