"""A linear projection of embeddings onto their first principal components, for drawing mu(z) in 2-D."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['Projection', 'principal_components']


@dataclass(frozen=True)
class Projection:
    """x -> (x - mean) @ components.T: the coordinates of x along each component."""

    mean: NDArray[np.float64]
    """(width,)."""
    components: NDArray[np.float64]
    """(count, width), orthonormal rows, by decreasing variance."""
    explained: NDArray[np.float64]
    """(count,) fraction of the points' total variance along each component (0 if they have none)."""

    def apply(self, points: NDArray[np.floating]) -> NDArray[np.float64]:
        """The coordinates of ``points`` (rows, width) along the components, (rows, count)."""
        projected: NDArray[np.float64] = (np.asarray(points, np.float64) - self.mean) @ self.components.T
        return projected

    def axis_label(self, index: int) -> str:
        """``PC 1 (52% of variance)`` for component 0."""
        return f'PC {index + 1} ({self.explained[index]:.0%} of variance)'


def principal_components(points: NDArray[np.floating], count: int = 2) -> Projection:
    """The first ``count`` principal components of ``points`` (rows, width), at most ``width`` of them.

    Each component's sign is fixed so that its largest coefficient is positive, so the same points
    always project the same way.

    Raises:
        ValueError: ``points`` is not a matrix with at least one row.
    """
    data = np.asarray(points, np.float64)
    if data.ndim != 2 or data.shape[0] == 0:
        msg = (
            f'principal components need a (rows, width) matrix with at least one row, got shape {data.shape}'
        )
        raise ValueError(msg)
    mean = data.mean(axis=0)
    _, singular, vt = np.linalg.svd(data - mean, full_matrices=False)
    count = min(count, vt.shape[0])
    components = vt[:count]
    largest = np.abs(components).argmax(axis=1)
    components = components * np.sign(components[np.arange(count), largest])[:, None]
    variance = singular**2
    total = variance.sum()
    explained = variance[:count] / total if total > 0 else np.zeros(count)
    return Projection(mean, components, explained)
