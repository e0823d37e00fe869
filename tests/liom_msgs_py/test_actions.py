"""Tests of liom_msgs_py.actions: per-component sampling of discrete actions."""

import numpy as np
from numpy.typing import NDArray

from liom_msgs_py.actions import sample_actions

Array = NDArray[np.float32]


def softmax(x: Array) -> Array:
    e = np.exp(x - x.max())
    return e / e.sum()  # type: ignore[no-any-return]


def test_sample_actions_follow_the_softmax_of_each_component():
    sizes = (3, 4)
    row = np.array([0.5, -1.0, 1.5, 0.2, 2.0, -0.5, 0.0], np.float32)
    draws = 20000
    logits = np.broadcast_to(row, (draws, row.size))
    noise = np.random.default_rng(0).gumbel(size=logits.shape).astype(np.float32)
    actions = sample_actions(logits, noise, sizes)
    assert actions.shape == (draws, 2)
    assert actions.dtype == np.int64
    offset = 0
    for k, size in enumerate(sizes):
        frequencies = np.bincount(actions[:, k], minlength=size) / draws
        assert frequencies.shape == (size,), k
        np.testing.assert_allclose(
            frequencies, softmax(row[offset : offset + size]), atol=0.02, err_msg=str(k)
        )
        offset += size


def test_sample_actions_of_a_single_component():
    row = np.array([0.0, 1.0, -1.0, 0.5, 0.0], np.float32)
    draws = 20000
    logits = np.broadcast_to(row, (draws, 5))
    noise = np.random.default_rng(1).gumbel(size=logits.shape).astype(np.float32)
    actions = sample_actions(logits, noise, (5,))
    assert actions.shape == (draws, 1)
    np.testing.assert_allclose(np.bincount(actions[:, 0], minlength=5) / draws, softmax(row), atol=0.02)
