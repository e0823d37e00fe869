import numpy as np
import pytest

from liom_msgs_py import model_checksum


def _tensors():
    return {'a': np.arange(6, dtype=np.float32).reshape(2, 3), 'b': np.ones(4, np.float32)}


def test_checksum_is_deterministic_and_hex():
    digest = model_checksum(_tensors())
    assert digest == model_checksum(_tensors())
    assert len(digest) == 64
    int(digest, 16)


@pytest.mark.parametrize(
    'change',
    [
        lambda t: {'a2': t['a'], 'b': t['b']},  # renamed
        lambda t: {'b': t['b'], 'a': t['a']},  # reordered
        lambda t: {'a': t['a'].reshape(3, 2), 'b': t['b']},  # reshaped, same data
        lambda t: {'a': t['a'] + np.float32(1e-6) * (np.arange(6) == 5).reshape(2, 3), 'b': t['b']},
        lambda t: {'a': t['a']},  # tensor removed
    ],
)
def test_checksum_changes_with_any_difference(change):
    assert model_checksum(change(_tensors())) != model_checksum(_tensors())


def test_checksum_treats_dtypes_as_float32():
    as_f64 = {k: v.astype(np.float64) for k, v in _tensors().items()}
    assert model_checksum(as_f64) == model_checksum(_tensors())
