"""One confidence interval: normal for an evaluation's 100 episodes, Student's t for 5 seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from liom_trainer.statistics import confidence_interval, format_estimate, format_mean, t_quantile_975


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


@pytest.mark.parametrize(
    ('mean', 'ci95', 'shown'),
    [
        (-13.2156, 1.547, '-13.22 +- 1.55'),  # a particle return: two decimals
        (-6.8213, 0.2104, '-6.82 +- 0.21'),
        (0.25196, 0.04106, '0.252 +- 0.041'),  # a foraging share over 100 episodes
        (0.24581, 0.00382, '0.2458 +- 0.0038'),  # ... over 10,000
        (0.5, 1e-9, '0.5000 +- 0.0000'),  # at most four decimals
        (0.2396, float('nan'), '0.240 +- nan'),  # one seed: the mean's size decides
        (-30.0, float('nan'), '-30.00 +- nan'),
        (0.0, 0.0, '0.00 +- 0.00'),
    ],
)
def test_an_estimate_shows_its_interval_to_two_significant_digits(mean, ci95, shown):
    assert format_estimate(mean, ci95) == shown


def test_a_mean_is_shown_with_the_interval_of_its_values():
    values = np.array([0.241, 0.2249, 0.2449, 0.2391, 0.25])
    assert format_mean(values) == format_estimate(float(values.mean()), float(confidence_interval(values)))
    assert format_mean(values) == '0.240 +- 0.012'
    assert format_mean(np.array([0.2396])) == '0.240 +- nan'
