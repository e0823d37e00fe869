"""The one 95% confidence interval used for evaluation returns, over episodes or over seeds."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ['confidence_interval', 'estimate_decimals', 'format_estimate', 'format_mean', 't_quantile_975']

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


def estimate_decimals(mean: float, ci95: float) -> int:
    """Decimals that show ``ci95`` to two significant digits (2 to 4 decimals).

    Without a finite, positive interval (one seed) the mean's own size decides, to three
    significant digits: a foraging share of 0.24 is shown as 0.240 and a particle return of
    -13.4 as -13.40, where a fixed two decimals would hide the foraging differences that matter.
    """
    reference, digits = (ci95, 1) if math.isfinite(ci95) and ci95 > 0 else (abs(mean), 2)
    if not math.isfinite(reference) or reference == 0:
        return 2
    return min(4, max(2, digits - math.floor(math.log10(reference))))


def format_estimate(mean: float, ci95: float) -> str:
    """``mean +- ci95`` at :func:`estimate_decimals`, as the results tables print it."""
    decimals = estimate_decimals(mean, ci95)
    return f'{mean:.{decimals}f} +- {ci95:.{decimals}f}'


def format_mean(values: NDArray[np.float64]) -> str:
    """The mean of 1-D ``values`` +- its 95% confidence interval, as :func:`format_estimate` prints it."""
    return format_estimate(float(values.mean()), float(confidence_interval(values)))
