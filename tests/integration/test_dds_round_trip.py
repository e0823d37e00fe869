import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.conftest import assert_batches_equal
from tests.integration.echo_node import TYPES
from tests.liom_msgs_py.test_codec import CODECS

from liom_msgs import msg as liom
from liom_msgs_py import topics

pytestmark = pytest.mark.ros


def test_every_message_type_round_trips_between_processes(nodes, probe, samples):
    echo = nodes.start('echo', [sys.executable, str(Path(__file__).with_name('echo_node.py'))])
    qos = topics.stream_qos()
    received: dict[str, list[Any]] = {name: [] for name in TYPES}
    publishers = {}
    subscriptions = []
    for name in TYPES:
        msg_type = getattr(liom, name)
        publishers[name] = probe.node.create_publisher(msg_type, f'echo/in/{name}', qos)
        subscriptions.append(
            probe.node.create_subscription(msg_type, f'echo/out/{name}', received[name].append, qos)
        )
    try:
        probe.spin_until(
            lambda: (
                (
                    all(p.get_subscription_count() >= 1 for p in publishers.values())
                    and all(s.get_publisher_count() >= 1 for s in subscriptions)
                )
                or echo.returncode() is not None
            ),
            timeout_s=30,
            what='the echo node to match all 16 endpoints',
        )
        assert echo.returncode() is None, echo.output()

        sent = {name: CODECS[name][0](samples[name], 1_234_567_890_987) for name in CODECS}
        tensor = liom.Tensor(name='w', shape=[2, 2], data=[1.0, -2.0, 3.5, np.float32(1e-7).item()])
        sent['Tensor'] = tensor
        for name, msg in sent.items():
            publishers[name].publish(msg)
        probe.spin_until(lambda: all(received.values()), timeout_s=30, what='every echoed message')

        for name in CODECS:
            (echoed,) = received[name]
            assert echoed is not sent[name]
            assert echoed == sent[name], name
            assert_batches_equal(CODECS[name][1](echoed), samples[name])
        (echoed_tensor,) = received['Tensor']
        assert list(echoed_tensor.shape) == [2, 2]
        assert echoed_tensor.data.tolist() == tensor.data.tolist()
    finally:
        for publisher in publishers.values():
            probe.node.destroy_publisher(publisher)
        for subscription in subscriptions:
            probe.node.destroy_subscription(subscription)
