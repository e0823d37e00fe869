import numpy as np
import pytest

from liom_msgs_py import MessageError, require_finite, require_length, require_rows, require_unique


def test_require_rows_reshapes_row_major():
    flat = np.arange(6, dtype=np.float32)
    rows = require_rows('M.f', flat, rows=2, dim=3)
    assert rows.shape == (2, 3)
    assert rows[1].tolist() == [3.0, 4.0, 5.0]


@pytest.mark.parametrize(('size', 'rows', 'dim'), [(5, 2, 3), (7, 2, 3), (0, 1, 1), (3, 0, 3)])
def test_require_rows_rejects_wrong_size(size, rows, dim):
    with pytest.raises(MessageError, match=rf'M\.f has {size} values, expected {rows} rows x {dim}'):
        require_rows('M.f', np.zeros(size, np.float32), rows=rows, dim=dim)


def test_require_length_names_field_and_counts():
    with pytest.raises(MessageError, match=r'AgentObservation\.reward has 2 values, expected 3'):
        require_length('AgentObservation.reward', np.zeros(2), 3)
    assert require_length('x', np.zeros(3), 3).shape == (3,)


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_require_finite_names_rows(bad):
    values = np.zeros((4, 2), np.float32)
    values[2, 1] = bad
    with pytest.raises(MessageError, match=r'M\.obs contains NaN or infinite values \(rows \[2\]\)'):
        require_finite('M.obs', values)


def test_require_finite_accepts_finite_and_empty():
    require_finite('x', np.ones((3, 2)))
    require_finite('x', np.zeros((0, 2)))


def test_require_unique_lists_repeats():
    with pytest.raises(MessageError, match=r'M\.copy repeats \[1\]'):
        require_unique('M.copy', np.array([0, 1, 1, 2], np.uint32))
    require_unique('M.copy', np.array([2, 0, 1], np.uint32))
