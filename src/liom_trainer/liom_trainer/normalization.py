"""Running statistics for the critic: standardised value targets, or rewards scaled by return std.

The authors' code (``double_speaker_listener/storage.py`` of GitHub ``uoe-agents/LIAM``) keeps a
running mean and variance of the returns of every chunk: the value head predicts returns in
standardised units, values are mapped back to reward units before the advantages are computed,
the statistics are then updated with the chunk's returns, and the value targets are those returns
standardised with the updated statistics. The critic's scale then no longer depends on the
rewards', which in shared actor-critic trunks keeps large value errors from inflating the
features the policy reads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['ReturnStatistics', 'RewardScaler']

_EPSILON = 1e-8
"""Added to the variance before its square root: a constant return stream divides by nothing."""


@dataclass(frozen=True)
class ReturnStatistics:
    """Mean and variance of every return seen so far (Chan et al.'s parallel update)."""

    count: float = 0.0
    mean: float = 0.0
    variance: float = 1.0
    """1 before any data: standardising is then the identity."""

    @property
    def std(self) -> float:
        """Standard deviation used to standardise."""
        return float(np.sqrt(self.variance + _EPSILON))

    def updated(self, returns: NDArray[np.float32]) -> ReturnStatistics:
        """The statistics after also seeing ``returns`` (any shape; every element counts once)."""
        batch = np.asarray(returns, np.float64).ravel()
        if batch.size == 0:
            return self
        batch_mean = float(batch.mean())
        batch_variance = float(batch.var())
        total = self.count + batch.size
        delta = batch_mean - self.mean
        mean = self.mean + delta * batch.size / total
        # Sums of squared deviations of both parts, plus the shift between their means.
        squares = self.variance * self.count + batch_variance * batch.size
        squares += delta * delta * self.count * batch.size / total
        return ReturnStatistics(total, mean, squares / total)

    def standardise(self, returns: NDArray[np.float32]) -> NDArray[np.float32]:
        """(R - mean) / std, in float32."""
        out: NDArray[np.float32] = ((returns - self.mean) / self.std).astype(np.float32)
        return out

    def restore(self, values: NDArray[np.float32]) -> NDArray[np.float32]:
        """The inverse of :meth:`standardise`: value-head outputs in reward units."""
        out: NDArray[np.float32] = (values * self.std + self.mean).astype(np.float32)
        return out

    def to_array(self) -> NDArray[np.float64]:
        """(count, mean, variance), for checkpoints."""
        return np.array([self.count, self.mean, self.variance], np.float64)

    @classmethod
    def from_array(cls, values: NDArray[np.float64]) -> ReturnStatistics:
        """Inverse of :meth:`to_array`.

        Raises:
            ValueError: ``values`` is not three finite numbers with a non-negative count and variance.
        """
        flat = np.asarray(values, np.float64).ravel()
        if flat.shape != (3,) or not np.isfinite(flat).all() or flat[0] < 0 or flat[2] < 0:
            msg = f'return statistics must be (count >= 0, mean, variance >= 0), got {flat.tolist()}'
            raise ValueError(msg)
        return cls(float(flat[0]), float(flat[1]), float(flat[2]))


@dataclass(frozen=True)
class RewardScaler:
    """Rewards divided by the running std of each copy's discounted return (no values involved).

    Each copy keeps G_t = gamma G_{t-1} + r_t, restarted at its episodes' first steps; the
    standard deviation of every G seen so far scales the rewards the A2C loss sees. Unlike
    standardising the value targets, the scale depends on the rewards alone, so it can be used
    with bootstrapped time limits (the scheme of common A2C/PPO reward normalisation). One G is
    kept per column of the chunks: a trainer fed by several arenas of the same width continues
    one arena's G with another's rewards, which only perturbs the scale estimate.
    """

    statistics: ReturnStatistics = ReturnStatistics()
    discounted: NDArray[np.float64] | None = None
    """G of each copy after the last chunk (``None``: no chunk yet, or episodes restarted)."""

    @property
    def scale(self) -> float:
        """What rewards are divided by."""
        return self.statistics.std

    def updated(
        self, reward: NDArray[np.float32], episode_start: NDArray[np.bool_], gamma: float
    ) -> RewardScaler:
        """The scaler after a chunk's rewards, (T, E), with ``episode_start`` (T, E) marking first steps."""
        copies = reward.shape[1]
        running = self.discounted
        if running is None or running.shape != (copies,):
            running = np.zeros(copies)
        values = np.empty(reward.shape, np.float64)
        for t in range(reward.shape[0]):
            running = gamma * running * ~episode_start[t] + reward[t]
            values[t] = running
        return RewardScaler(self.statistics.updated(values.astype(np.float32)), running)

    def restarted(self) -> RewardScaler:
        """The scaler with every copy's G dropped (all episodes begin anew; statistics kept)."""
        return RewardScaler(self.statistics, None)
