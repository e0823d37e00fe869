"""Field checks shared by every decoder; each raises :class:`MessageError` naming the field."""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from liom_msgs_py.errors import MessageError

__all__ = ['require_finite', 'require_length', 'require_rows', 'require_unique']

ScalarT = TypeVar('ScalarT', bound=np.generic)


def require_length(field: str, values: NDArray[ScalarT], expected: int) -> NDArray[ScalarT]:
    """Return ``values`` if it has exactly ``expected`` entries.

    Args:
        field: Qualified field name for the error, e.g. ``AgentObservation.reward``.
        values: One-dimensional array of the field's values.
        expected: Required number of entries.

    Raises:
        MessageError: The length differs.

    """
    if values.shape[0] != expected:
        msg = f'{field} has {values.shape[0]} values, expected {expected} (one per copy)'
        raise MessageError(msg)
    return values


def require_rows(
    field: str,
    flat: NDArray[ScalarT],
    rows: int,
    dim: int,
) -> NDArray[ScalarT]:
    """Reshape a row-major flattened field into ``(rows, dim)``, checking its size first.

    Args:
        field: Qualified field name for the error.
        flat: One-dimensional array of ``rows * dim`` values.
        rows: Number of entries (copies) in the message.
        dim: Length of one row.

    Returns:
        A ``(rows, dim)`` view of ``flat``.

    Raises:
        MessageError: The size is not ``rows * dim``.

    """
    if flat.shape[0] != rows * dim:
        msg = f'{field} has {flat.shape[0]} values, expected {rows} rows x {dim} = {rows * dim}'
        raise MessageError(msg)
    return flat.reshape(rows, dim)


def require_finite(field: str, values: NDArray[np.floating]) -> NDArray[np.floating]:
    """Return ``values`` if none of them is NaN or infinite.

    Args:
        field: Qualified field name for the error.
        values: Array of any shape; for two-dimensional arrays the offending rows are named.

    Raises:
        MessageError: Some value is NaN or infinite.

    """
    bad = ~np.isfinite(values)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(values.shape[0], -1).any(axis=1)).tolist() if values.ndim else []
        msg = f'{field} contains NaN or infinite values (rows {rows})'
        raise MessageError(msg)
    return values


def require_unique(field: str, values: NDArray[ScalarT]) -> NDArray[ScalarT]:
    """Return ``values`` if no entry repeats.

    Args:
        field: Qualified field name for the error.
        values: One-dimensional array.

    Raises:
        MessageError: An entry appears twice.

    """
    uniq, counts = np.unique(values, return_counts=True)
    if (counts > 1).any():
        msg = f'{field} repeats {uniq[counts > 1].tolist()}; each copy may appear once'
        raise MessageError(msg)
    return values
