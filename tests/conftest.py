"""Fixtures shared by every test: sample batches and the ROS process harness.

The harness gives each test session its own ROS domain (reserved through domain_coordinator, so
parallel runs on one machine never share one) with discovery limited to localhost, starts real node
processes through liom_trainer.processes.ProcessGroup, waits on the ROS graph instead of sleeping,
and stops every process when the test ends, failed or not, attaching their output to the report.
"""

from __future__ import annotations

import os

# As the liom command does (liom_trainer.cli): BLAS threads only synchronise on the trainer's
# small products, and on a busy machine they made in-process training many times slower.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from domain_coordinator import domain_id
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from tests.suite_order import longest_first

from liom_msgs_py import (
    AgentActionBatch,
    AgentEmbeddingBatch,
    AgentObservationBatch,
    ModelWeights,
    OpponentActionBatch,
    OpponentEpisodeBatch,
    OpponentObservationBatch,
    StepKeys,
)
from liom_trainer.processes import ProcessGroup

REPO = Path(__file__).resolve().parents[1]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Run the files with the longest tests first (tests/suite_order.py says why)."""
    default_s = config.getoption('timeout', None) or config.getini('timeout') or 0
    items[:] = longest_first(items, float(default_s))


def make_keys(n: int, episode: int = 3, step: int = 7) -> StepKeys:
    """Keys for copies 0..n-1, all in the same episode and step."""
    return StepKeys(
        copy=np.arange(n, dtype=np.uint32),
        episode=np.full(n, episode, np.uint64),
        step=np.full(n, step, np.uint32),
    )


def make_samples(rng: np.random.Generator, n: int = 3) -> dict[str, Any]:
    """One valid batch of every message type, with random content."""
    keys = make_keys(n)
    f32 = np.float32
    return {
        'AgentObservation': AgentObservationBatch(
            arena='/arena_0',
            keys=keys,
            observation=rng.normal(size=(n, 13)).astype(f32),
            reward=rng.normal(size=n).astype(f32),
            terminated=rng.random(n) < 0.5,
            truncated=rng.random(n) < 0.5,
        ),
        'AgentAction': AgentActionBatch(
            arena='/arena_0', keys=keys, action=rng.integers(0, 5, (n, 2), dtype=np.int32), model_version=4
        ),
        'AgentEmbedding': AgentEmbeddingBatch(
            arena='/arena_0',
            keys=keys,
            mean=rng.normal(size=(n, 15)).astype(f32),
            log_var=rng.normal(size=(n, 15)).astype(f32),
            model_version=4,
        ),
        'OpponentObservation': OpponentObservationBatch(
            arena='/arena_0', keys=keys, observation=rng.normal(size=(n, 5)).astype(f32)
        ),
        'OpponentAction': OpponentActionBatch(
            arena='/arena_0', keys=keys, action=rng.integers(0, 50, (n, 1), dtype=np.int32)
        ),
        'OpponentEpisode': OpponentEpisodeBatch(
            arena='/arena_0',
            copy=keys.copy,
            episode=keys.episode,
            opponent_set='speaker_listener',
            opponent_id=rng.integers(0, 10, n, dtype=np.uint32),
        ),
        'ModelUpdate': ModelWeights(
            version=12,
            environment='speaker_listener',
            method='liom',
            config={'latent_dim': 15, 'hidden': 128},
            tensors={
                'encoder.lstm.weight_ih': rng.normal(size=(512, 19)).astype(f32),
                'policy.bias': rng.normal(size=5).astype(f32),
                'scalar': np.asarray(2.5, f32),
            },
            trained_arenas=('/arena_1', '/arena_0', '/arena_1'),
            rollout_length=5,
            learned_chunks={'/arena_0': 7, '/arena_1': 9},
        ),
    }


def assert_batches_equal(a: Any, b: Any) -> None:
    """Compare two batches field by field (arrays exactly, nested keys and tensors included)."""
    assert type(a) is type(b)
    for name, left in vars(a).items():
        right = getattr(b, name)
        if isinstance(left, StepKeys):
            assert_batches_equal(left, right)
        elif isinstance(left, np.ndarray):
            assert left.dtype == right.dtype, name
            np.testing.assert_array_equal(left, right, err_msg=name)
        elif name == 'tensors':
            assert list(left) == list(right)
            for key in left:
                np.testing.assert_array_equal(left[key], right[key], err_msg=key)
        else:
            assert left == right, name


@pytest.fixture
def samples() -> dict[str, Any]:
    """One valid batch of every message type."""
    return make_samples(np.random.default_rng(0))


@pytest.fixture(scope='session')
def ros_domain() -> Iterator[int]:
    """A ROS domain reserved for this test session, discovery limited to localhost."""
    with domain_id() as domain:
        patch = pytest.MonkeyPatch()
        patch.setenv('ROS_DOMAIN_ID', str(domain))
        patch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        try:
            yield domain
        finally:
            patch.undo()


class Probe:
    """An rclpy node inside the test process, for publishing, subscribing and graph queries."""

    def __init__(self, context: Context) -> None:
        self.context = context
        self.node = Node('test_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Spin the probe until ``condition()`` holds; fail naming ``what`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout_s} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def topics_of(self, node_name: str, namespace: str) -> tuple[set[str], set[str]]:
        """Return (subscribed, published) topic names of a node, read from the ROS graph."""
        subs = self.node.get_subscriber_names_and_types_by_node(node_name, namespace)
        pubs = self.node.get_publisher_names_and_types_by_node(node_name, namespace)
        return {name for name, _ in subs}, {name for name, _ in pubs}

    def has_node(self, node_name: str, namespace: str) -> bool:
        """Return whether the graph lists ``namespace/node_name``."""
        return (node_name, namespace) in self.node.get_node_names_and_namespaces()


@pytest.fixture(scope='session')
def probe(ros_domain: int) -> Iterator[Probe]:
    """A probe node in the session's ROS domain, with its own rclpy context."""
    context = Context()
    rclpy.init(context=context)
    probe = Probe(context)
    try:
        yield probe
    finally:
        probe.executor.shutdown()
        probe.node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.fixture
def nodes(ros_domain: int, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[ProcessGroup]:
    """A process group in the session's ROS domain; stopped, logs reported, when the test ends."""
    group = ProcessGroup(log_dir=tmp_path / 'logs', env=dict(os.environ), grace_s=5.0)
    try:
        yield group
    finally:
        group.stop()
        for name, process in group.processes.items():
            request.node.add_report_section('teardown', f'node {name}', process.output()[-5000:])
