"""The one 95% confidence interval used for evaluation returns, over episodes or over seeds."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ['confidence_interval', 't_quantile_975']

_T_975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
          2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
          2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)  # fmt: skip
"""Two-sided 95% quantiles of Student's t for 1..30 degrees of freedom."""


def t_quantile_975(dof: int) -> float:
    """The 0.975 quantile of Student's t with ``dof`` degrees of freedom (normal, 1.96, beyond 30)."""
    if dof < 1:
        return math.nan
    return _T_975[dof - 1] if dof <= len(_T_975) else 1.96


def confidence_interval(values: NDArray[np.float64], axis: int = 0) -> NDArray[np.float64]:
    """Half-width of the Student-t 95% confidence interval of the mean along ``axis``.

    NaN where fewer than two values are given. For the 100 episodes of an evaluation this is the
    normal interval (1.96 standard errors); for 5 seeds t = 2.776.
    """
    count = values.shape[axis]
    if count < 2:
        shape = values.shape[:axis] + values.shape[axis + 1 :]
        return np.full(shape, np.nan)
    spread: NDArray[np.float64] = values.std(axis=axis, ddof=1) / math.sqrt(count)
    return t_quantile_975(count - 1) * spread
