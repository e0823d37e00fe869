"""Discrete actions as the messages carry them: integer components, each drawn from its own softmax."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['sample_actions']

Array = NDArray[np.float32]


def sample_actions(logits: Array, noise: Array, sizes: tuple[int, ...]) -> NDArray[np.int64]:
    """Gumbel-max draws from softmax(logits) per component, given standard Gumbel ``noise``."""
    scores = logits + noise
    out: NDArray[np.int64]
    if len(sizes) == 1:
        out = scores.argmax(axis=1)[:, None]
        return out
    out = np.empty((logits.shape[0], len(sizes)), np.int64)
    offset = 0
    for k, size in enumerate(sizes):
        out[:, k] = scores[:, offset : offset + size].argmax(axis=1)
        offset += size
    return out
