"""A bag recorded from real nodes opens in Foxglove's own decoder, with no .msg file and no project code.

Foxglove Studio reads ROS 2 MCAP bags with ``mcap-ros2-support``, which needs the message definitions
inside the file. The recorder writes them there (rosbags embeds each type's full definition, nested
types included); this test keeps it so: it decodes every message of a recorded bag in a separate
Python process that imports only ``mcap`` and ``mcap-ros2-support`` (``mcap_decode.py``), and checks
the decoded fields against the project's own reader.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.model_configs import liom_config
from tests.recording import ARENA, record_episodes

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.local_agent import model_update
from liom_msgs.msg import ModelUpdate
from liom_msgs_py import encode_model_update, topics
from liom_trainer.bags import message_counts, read_messages

pytestmark = pytest.mark.ros

DECODE = Path(__file__).with_name('mcap_decode.py')


def decode_alone(mcap: Path, cwd: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Every message of ``mcap`` as decoded by mcap-ros2-support in a process of its own."""
    environment = {k: v for k, v in os.environ.items() if k not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')}
    done = subprocess.run(
        [sys.executable, '-I', str(DECODE), str(mcap)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=environment,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    return lines[:-1], lines[-1]['imported']


def test_every_message_of_a_recorded_bag_decodes_with_mcap_ros2_alone(nodes, probe, tmp_path):
    # A model update on the bag's model topic too: its Tensor array is the one nested liom_msgs type.
    publisher = probe.node.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
    try:
        publisher.publish(encode_model_update(model_update(AgentModel(liom_config()), version=3), 0))
        bag = record_episodes(nodes, probe, tmp_path, 'run', copies=2, episodes=2, seed=2)
    finally:
        probe.node.destroy_publisher(publisher)
    (mcap,) = bag.glob('*.mcap')
    decoded, imported = decode_alone(mcap, tmp_path)
    assert imported == []  # nothing of the project, rclpy or rosbags took part

    counts = message_counts(bag)
    assert counts[topics.MODEL] == 1
    assert all(counts[f'{ARENA}/{t}'] > 0 for t in (*topics.LOCAL_TOPICS, *topics.PRIVILEGED_TOPICS))
    by_topic: dict[str, list[dict[str, Any]]] = {}
    for message in decoded:
        assert message['encoding'] == 'ros2msg'
        by_topic.setdefault(message['topic'], []).append(message)
    assert {topic: len(messages) for topic, messages in by_topic.items()} == {
        topic: count for topic, count in counts.items() if count
    }
    for topic, messages in by_topic.items():
        ours = list(read_messages(bag, [topic]))
        assert {m['schema'] for m in messages} == {ours[0].msgtype}
        for theirs, mine in zip(messages, ours, strict=True):
            fields, message = theirs['fields'], mine.message
            assert fields['header']['stamp'] == {
                'sec': message.header.stamp.sec,
                'nanosec': message.header.stamp.nanosec,
            }
            if hasattr(message, 'arena'):
                assert fields['arena'] == message.arena
                assert fields['copy'] == message.copy.tolist()
            for name in ('observation', 'action', 'mean', 'log_var', 'reward', 'terminated', 'opponent_id'):
                if hasattr(message, name):
                    np.testing.assert_array_equal(
                        np.asarray(fields[name]), np.asarray(getattr(message, name)), err_msg=name
                    )
    (model,) = by_topic[topics.MODEL]
    (recorded,) = [r.message for r in read_messages(bag, [topics.MODEL])]
    assert model['fields']['version'] == recorded.version == 3
    assert model['fields']['checksum'] == recorded.checksum
    assert [t['name'] for t in model['fields']['tensors']] == [t.name for t in recorded.tensors]
    for theirs, mine in zip(model['fields']['tensors'], recorded.tensors, strict=True):
        np.testing.assert_array_equal(np.asarray(theirs['data'], np.float32), mine.data)
        assert theirs['shape'] == mine.shape.tolist()
