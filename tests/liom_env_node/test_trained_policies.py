"""Tests of liom_env_node.trained_policies: weights files, their checks, and batched sampling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from liom_env_node.environments import (
    FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS,
    FORAGING_FULL_SIGHT_POLICY_WEIGHTS,
    FORAGING_HELD_OUT_POLICY_WEIGHTS,
    FORAGING_POLICY_WEIGHTS,
)
from liom_env_node.message_maps import HELD_OUT_NAVIGATOR_WEIGHTS, NAVIGATOR_WEIGHTS
from liom_env_node.trained_policies import (
    PolicyWeights,
    TrainedPolicies,
    load_policy_weights,
    save_policy_weights,
    shipped_weights,
)
from liom_msgs_py.archive import ArchiveError, write_archive


def random_weights(members: int = 3, sizes: tuple[int, ...] = (5,), seed: int = 0) -> PolicyWeights:
    rng = np.random.default_rng(seed)
    shapes = [(7, 8), (8, 8), (8, sum(sizes))]
    layers = tuple(
        (
            rng.normal(size=(members, fan_in, fan_out)).astype(np.float32),
            rng.normal(size=(members, fan_out)).astype(np.float32),
        )
        for fan_in, fan_out in shapes
    )
    return PolicyWeights(tuple(f'm{k}' for k in range(members)), layers, sizes, {'seed': seed})


def reference_logits(weights: PolicyWeights, member: int, observation: np.ndarray) -> np.ndarray:
    x = observation.astype(np.float64)
    for index, (weight, bias) in enumerate(weights.layers):
        x = x @ weight[member] + bias[member]
        if index < len(weights.layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def test_weights_round_trip_through_a_file(tmp_path: Path) -> None:
    weights = random_weights(sizes=(5, 5))
    path = tmp_path / 'policies.npz'
    save_policy_weights(path, weights)
    loaded = load_policy_weights(path, observation_dim=7, action_sizes=(5, 5))
    assert loaded.names == weights.names
    assert loaded.action_sizes == (5, 5)
    assert loaded.provenance == {'seed': 0}
    for (w, b), (lw, lb) in zip(weights.layers, loaded.layers, strict=True):
        np.testing.assert_array_equal(w, lw)
        np.testing.assert_array_equal(b, lb)


def test_each_row_uses_its_own_members_network() -> None:
    weights = random_weights(members=4)
    family = TrainedPolicies(weights)
    observation = np.random.default_rng(1).normal(size=(6, 7)).astype(np.float32)
    variant = np.array([3, 0, 2, 2, 1, 3])
    logits = family.logits(variant, observation)
    for row, member in enumerate(variant):
        np.testing.assert_allclose(
            logits[row],
            reference_logits(weights, member, observation[row : row + 1])[0],
            rtol=1e-5,
            atol=1e-5,
        )


def test_actions_are_sampled_from_the_softmax_of_each_member() -> None:
    weights = random_weights(members=2, seed=3)
    family = TrainedPolicies(weights)
    rows = 20000
    observation = np.broadcast_to(np.linspace(-1, 1, 7, dtype=np.float32), (rows, 7)).copy()
    variant = np.repeat([0, 1], rows // 2)
    actions, _ = family.act_as(variant, observation, family.initial_state(rows), np.random.default_rng(4))
    for member in (0, 1):
        logits = reference_logits(weights, member, observation[:1])[0]
        expected = np.exp(logits - logits.max())
        expected /= expected.sum()
        frequencies = np.bincount(actions[variant == member, 0], minlength=5) / (rows // 2)
        np.testing.assert_allclose(frequencies, expected, atol=0.02)


def test_select_keeps_the_chosen_members_in_order() -> None:
    weights = random_weights(members=4)
    chosen = weights.select([2, 0])
    assert chosen.names == ('m2', 'm0')
    np.testing.assert_array_equal(chosen.layers[1][0][0], weights.layers[1][0][2])


def _write(path: Path, arrays: dict[str, np.ndarray], names: list[str], sizes: list[int]) -> Path:
    write_archive(path, 'liom-opponent-policies', arrays, {'names': names, 'action_sizes': sizes})
    return path


def _layers(weights: PolicyWeights) -> dict[str, np.ndarray]:
    out = {}
    for index, (weight, bias) in enumerate(weights.layers):
        out[f'layer{index}.weight'] = weight
        out[f'layer{index}.bias'] = bias
    return out


@pytest.mark.parametrize(
    ('change', 'match'),
    [
        (lambda a: a.pop('layer1.bias'), r'are not layer0..layer\d weights and biases'),
        (
            lambda a: a.update({'layer1.weight': a['layer1.weight'][:, :5]}),
            'reads 5 inputs but the layer before gives 8',
        ),
        (lambda a: a.update({'layer2.bias': a['layer2.bias'].astype(np.float64)}), 'weights must be float32'),
        (lambda a: a['layer0.weight'].__setitem__((0, 0, 0), np.nan), 'weights must be finite'),
        (
            lambda a: a.update(
                {'layer2.weight': a['layer2.weight'][:, :, :4], 'layer2.bias': a['layer2.bias'][:, :4]}
            ),
            r'gives 4 logits but the action sizes \(5,\) need 5',
        ),
        (
            lambda a: a.update(
                {'layer0.weight': a['layer0.weight'][:2], 'layer0.bias': a['layer0.bias'][:2]}
            ),
            'holds 2 members but 3 names are given',
        ),
    ],
)
def test_damaged_weights_files_are_refused_with_the_reason(tmp_path: Path, change, match: str) -> None:
    arrays = _layers(random_weights())
    change(arrays)
    path = _write(tmp_path / 'bad.npz', arrays, ['m0', 'm1', 'm2'], [5])
    with pytest.raises(ArchiveError, match=match):
        load_policy_weights(path)


def test_weights_for_other_spaces_are_refused(tmp_path: Path) -> None:
    path = tmp_path / 'policies.npz'
    save_policy_weights(path, random_weights())
    with pytest.raises(ArchiveError, match='read 7 observation values, the opponent has 16'):
        load_policy_weights(path, observation_dim=16)
    with pytest.raises(ArchiveError, match=r'actions of sizes \(5,\), expected \(6,\)'):
        load_policy_weights(path, action_sizes=(6,))


def test_files_that_are_not_weights_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ArchiveError, match='no such checkpoint file'):
        load_policy_weights(tmp_path / 'missing.npz')
    pickled = tmp_path / 'pickled.npz'
    np.savez(pickled, layer0=np.array([{'code': 'run me'}], dtype=object))
    with pytest.raises(ArchiveError, match='not a readable checkpoint'):
        load_policy_weights(pickled)
    other = tmp_path / 'other.npz'
    write_archive(other, 'liom-training', {}, {})
    with pytest.raises(
        ArchiveError, match="is a 'liom-training' checkpoint, expected 'liom-opponent-policies'"
    ):
        load_policy_weights(other)


@pytest.mark.parametrize(
    ('name', 'members', 'observation_dim', 'sizes'),
    [
        (NAVIGATOR_WEIGHTS, 10, 16, (5,)),
        (FORAGING_POLICY_WEIGHTS, 6, 18, (6,)),
        (FORAGING_FULL_SIGHT_POLICY_WEIGHTS, 6, 18, (6,)),
        (HELD_OUT_NAVIGATOR_WEIGHTS, 10, 16, (5,)),
        (FORAGING_HELD_OUT_POLICY_WEIGHTS, 6, 18, (6,)),
        (FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS, 6, 18, (6,)),
    ],
)
def test_shipped_weights_are_small_and_say_how_they_were_trained(
    name, members, observation_dim, sizes
) -> None:
    path = shipped_weights(name)
    assert path.stat().st_size < 512 * 1024
    weights = load_policy_weights(path, observation_dim, sizes)
    assert weights.members == members
    assert len(set(weights.names)) == members
    assert 'revision' in weights.provenance
    assert weights.provenance['config']['seed'] == 0
    held_out = 'held_out' in name
    assert weights.provenance['config'].get('opponent_set', 'training') == (
        'held_out' if held_out else 'training'
    )
    assert all(member.startswith('held-out-') == held_out for member in weights.names)
