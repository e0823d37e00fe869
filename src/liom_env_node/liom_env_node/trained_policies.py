"""Opponents whose policy is a trained network, loaded from a weights file shipped with the package.

A member maps its own observation to action logits with a ReLU MLP (the policy part of the
trainer's actor-critic: hidden layers, then one logit layer; no value head) and samples each
action component from its softmax, so it is stochastic at run time. The members of a
:class:`TrainedPolicies` family have networks of the same shapes, stacked on a leading member
axis, and act for any mix of members in one batched call.

Weights files are LIOM archives (:mod:`liom_msgs_py.archive`: arrays plus JSON metadata, read
without unpickling) of kind :data:`POLICY_WEIGHTS`:

* ``layer<i>.weight`` (members, in, out) and ``layer<i>.bias`` (members, out), float32, for
  i = 0..L-1, the last layer giving the concatenated logits;
* metadata ``names`` (one per member), ``action_sizes`` and ``provenance`` (how the weights were
  trained: command, revision, seeds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from liom_env_node.opponents import OpponentFamily
from liom_msgs_py.actions import sample_actions
from liom_msgs_py.archive import ArchiveError, read_archive, write_archive

__all__ = [
    'POLICY_WEIGHTS',
    'PolicyWeights',
    'TrainedPolicies',
    'load_policy_weights',
    'save_policy_weights',
    'shipped_weights',
]

POLICY_WEIGHTS = 'liom-opponent-policies'
"""Archive kind of an opponent weights file."""

Array = NDArray[np.float32]


@dataclass(frozen=True)
class PolicyWeights:
    """The MLP policies of a family's members, stacked on a leading member axis."""

    names: tuple[str, ...]
    """One name per member, in member order."""
    layers: tuple[tuple[Array, Array], ...]
    """(weight (members, in, out), bias (members, out)) per layer; ReLU between layers."""
    action_sizes: tuple[int, ...]
    """Categories of each action component; the last layer's width is their sum."""
    provenance: Mapping[str, Any] = field(default_factory=dict)
    """How the weights were produced (command, revision, seeds), kept in the file."""

    def __post_init__(self) -> None:
        _check_shapes(self)

    @property
    def members(self) -> int:
        """Number of members."""
        return len(self.names)

    @property
    def observation_dim(self) -> int:
        """Width of the observation the networks read."""
        return int(self.layers[0][0].shape[1])

    def select(self, members: Sequence[int]) -> PolicyWeights:
        """The weights of some members only, in the given order."""
        index = np.asarray(members, dtype=np.int64)
        return PolicyWeights(
            tuple(self.names[k] for k in index),
            tuple((weight[index], bias[index]) for weight, bias in self.layers),
            self.action_sizes,
            self.provenance,
        )


def _check_shapes(weights: PolicyWeights) -> None:
    """Raise ValueError naming the first layer whose shape, dtype or values do not fit."""
    if not weights.layers:
        msg = 'a policy needs at least one layer'
        raise ValueError(msg)
    members = len(weights.names)
    width: int | None = None
    for index, (weight, bias) in enumerate(weights.layers):
        name = f'layer{index}'
        if weight.dtype != np.float32 or bias.dtype != np.float32:
            msg = f'{name}: weights must be float32, got {weight.dtype} and {bias.dtype}'
            raise ValueError(msg)
        if weight.ndim != 3 or bias.shape != (weight.shape[0], weight.shape[2]):
            msg = (
                f'{name}: weight must be (members, in, out) and bias (members, out), '
                f'got {weight.shape} and {bias.shape}'
            )
            raise ValueError(msg)
        if weight.shape[0] != members:
            msg = f'{name}: holds {weight.shape[0]} members but {members} names are given'
            raise ValueError(msg)
        if width is not None and weight.shape[1] != width:
            msg = f'{name}: reads {weight.shape[1]} inputs but the layer before gives {width}'
            raise ValueError(msg)
        if not (np.isfinite(weight).all() and np.isfinite(bias).all()):
            msg = f'{name}: weights must be finite'
            raise ValueError(msg)
        width = int(weight.shape[2])
    if not weights.action_sizes or min(weights.action_sizes) < 1:
        msg = f'action sizes must be positive, got {weights.action_sizes}'
        raise ValueError(msg)
    if width != sum(weights.action_sizes):
        need = sum(weights.action_sizes)
        msg = f'the last layer gives {width} logits but the action sizes {weights.action_sizes} need {need}'
        raise ValueError(msg)


def save_policy_weights(path: Path, weights: PolicyWeights) -> None:
    """Atomically write ``weights`` as an opponent weights file."""
    arrays: dict[str, NDArray[Any]] = {}
    for index, (weight, bias) in enumerate(weights.layers):
        arrays[f'layer{index}.weight'] = weight
        arrays[f'layer{index}.bias'] = bias
    metadata = {
        'names': list(weights.names),
        'action_sizes': list(weights.action_sizes),
        'provenance': dict(weights.provenance),
    }
    write_archive(path, POLICY_WEIGHTS, arrays, metadata)


def load_policy_weights(
    path: Path, observation_dim: int | None = None, action_sizes: tuple[int, ...] | None = None
) -> PolicyWeights:
    """Read an opponent weights file, checking it against the expected spaces when given.

    Raises:
        ArchiveError: The file is missing, not an opponent weights file, incomplete, or its
            networks do not fit each other or the expected observation width and action sizes.
    """
    arrays, metadata = read_archive(path, POLICY_WEIGHTS)
    try:
        names = tuple(str(name) for name in metadata['names'])
        sizes = tuple(int(size) for size in metadata['action_sizes'])
        provenance = dict(metadata.get('provenance', {}))
        count = len(arrays) // 2
        expected = {f'layer{i}.{part}' for i in range(count) for part in ('weight', 'bias')}
        if set(arrays) != expected:
            msg = f'arrays {sorted(arrays)} are not layer0..layer{count - 1} weights and biases'
            raise ValueError(msg)
        layers = tuple((arrays[f'layer{i}.weight'], arrays[f'layer{i}.bias']) for i in range(count))
        weights = PolicyWeights(names, layers, sizes, provenance)
    except (KeyError, TypeError, ValueError) as error:
        msg = f'{path}: not a usable opponent weights file: {error}'
        raise ArchiveError(msg) from error
    if observation_dim is not None and weights.observation_dim != observation_dim:
        msg = (
            f'{path}: the policies read {weights.observation_dim} observation values, '
            f'the opponent has {observation_dim}'
        )
        raise ArchiveError(msg)
    if action_sizes is not None and weights.action_sizes != tuple(action_sizes):
        msg = (
            f'{path}: the policies choose actions of sizes {weights.action_sizes}, '
            f'expected {tuple(action_sizes)}'
        )
        raise ArchiveError(msg)
    return weights


def shipped_weights(name: str) -> Path:
    """Path of a weights file shipped in this package's ``weights`` directory."""
    return Path(str(resources.files('liom_env_node') / 'weights' / name))


class TrainedPolicies(OpponentFamily):
    """Members that sample from the softmax of their own MLP on their observation.

    Args:
        weights: The members' networks.
    """

    def __init__(self, weights: PolicyWeights) -> None:
        self.weights = weights
        self.action_sizes = weights.action_sizes

    def logits(self, variant: NDArray[np.int64], observation: Array) -> Array:
        """Logits of member ``variant[i]`` on row ``i``, shape (copies, sum(action_sizes))."""
        x = observation.astype(np.float32, copy=False)
        layers = self.weights.layers
        for index, (weight, bias) in enumerate(layers):
            # Each row multiplies its own member's matrix: one batched product for any mix.
            x = np.matmul(x[:, None, :], weight[variant])[:, 0] + bias[variant]
            if index < len(layers) - 1:
                np.maximum(x, np.float32(0.0), out=x)
        return x

    def act_as(
        self,
        variant: NDArray[np.int64],
        observation: Array,
        state: Array,
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], Array]:
        """Sample each copy's action from its member's policy."""
        logits = self.logits(variant, observation)
        noise = rng.gumbel(size=logits.shape).astype(np.float32)
        return sample_actions(logits, noise, self.action_sizes), state
