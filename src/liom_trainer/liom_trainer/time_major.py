"""Stacking per-step arrays into time-major chunks."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

__all__ = ['stack_steps']

_Array = TypeVar('_Array', bound=np.ndarray[Any, Any])


def stack_steps(parts: Sequence[_Array]) -> _Array:
    """``np.stack(parts)`` for a handful of equally shaped arrays, at a third of its cost.

    A chunk is assembled from ~20 stacks of 5 small arrays each; ``np.stack``'s generic checks
    cost more than the copies.
    """
    first = parts[0]
    out = np.empty((len(parts), *first.shape), first.dtype)
    for index, part in enumerate(parts):
        out[index] = part
    return out  # type: ignore[return-value]
