"""Tests of liom_trainer.projection: principal components find the directions the points vary along."""

from __future__ import annotations

import numpy as np
import pytest

from liom_trainer.projection import principal_components


def test_points_on_a_plane_project_onto_it_with_their_distances_kept():
    rng = np.random.default_rng(0)
    basis = np.linalg.qr(rng.normal(size=(6, 2)))[0].T  # two orthonormal directions in 6-D
    coefficients = rng.normal(size=(200, 2)) * np.array([3.0, 1.0])
    points = coefficients @ basis + 5.0
    projection = principal_components(points)
    projected = projection.apply(points)
    assert projected.shape == (200, 2)
    np.testing.assert_allclose(projection.explained.sum(), 1.0, atol=1e-9)
    assert projection.explained[0] > projection.explained[1] > 0.05
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    np.testing.assert_allclose(
        np.linalg.norm(projected[:, None] - projected[None], axis=-1), distances, atol=1e-9
    )
    np.testing.assert_allclose(projected.mean(axis=0), 0.0, atol=1e-9)
    assert projection.axis_label(0).startswith('PC 1 (')


def test_the_signs_are_fixed_so_the_same_points_always_project_the_same_way():
    points = np.random.default_rng(1).normal(size=(50, 4))
    first, second = principal_components(points), principal_components(points[::-1].copy())
    np.testing.assert_allclose(first.components, second.components, atol=1e-9)
    assert (first.components[np.arange(2), np.abs(first.components).argmax(axis=1)] > 0).all()


@pytest.mark.parametrize(
    ('points', 'count'),
    [(np.ones((5, 3)), 2), (np.arange(6.0).reshape(6, 1), 1)],
)
def test_degenerate_points_give_no_variance_or_as_many_components_as_dimensions(points, count):
    projection = principal_components(points)
    assert projection.components.shape == (count, points.shape[1])
    if np.ptp(points) == 0:
        np.testing.assert_array_equal(projection.explained, np.zeros(count))
        np.testing.assert_allclose(projection.apply(points), 0.0)


def test_an_empty_matrix_is_refused():
    with pytest.raises(
        ValueError, match=r'need a \(rows, width\) matrix with at least one row, got shape \(0, 3\)'
    ):
        principal_components(np.zeros((0, 3)))
