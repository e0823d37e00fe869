"""One confidence interval: normal for an evaluation's 100 episodes, Student's t for 5 seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from liom_trainer.statistics import confidence_interval, t_quantile_975


def test_100_episodes_get_the_normal_interval():
    values = np.random.default_rng(0).normal(size=100)
    expected = 1.96 * values.std(ddof=1) / 10.0
    assert float(confidence_interval(values)) == pytest.approx(expected)


def test_five_seeds_get_students_t_per_column():
    values = np.array([[1.0, 2.0], [2.0, 2.0], [3.0, 2.0], [4.0, 2.0], [5.0, 2.0]])
    half = confidence_interval(values, axis=0)
    assert half[0] == pytest.approx(2.776 * math.sqrt(2.5) / math.sqrt(5))
    assert half[1] == 0.0


@pytest.mark.parametrize(('dof', 'quantile'), [(1, 12.706), (4, 2.776), (30, 2.042), (31, 1.96)])
def test_t_quantiles(dof, quantile):
    assert t_quantile_975(dof) == quantile


def test_one_value_has_no_interval():
    assert math.isnan(float(confidence_interval(np.array([3.0]))))
    assert np.isnan(confidence_interval(np.ones((1, 4)), axis=0)).all()
