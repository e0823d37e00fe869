"""The recorder node: chosen LIOM topics into an MCAP bag under ``bags/``, straight from raw CDR.

Subscribes with ``raw=True`` to each chosen topic of each arena (and to ``/liom/model`` if
chosen), with the QoS the topic is published with, and appends the received bytes to the bag.
SIGINT or SIGTERM closes the bag cleanly (metadata and index written), then the node prints one
``LIOM_RECORDER`` JSON line with the bag's path and per-topic counts. Every ``flush_period_s`` the
open chunk is closed and written out, so a recorder killed outright (SIGKILL, power cut) loses at
most the messages of its last period: ``liom recover-bag`` rebuilds a complete bag from the rest.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from liom_msgs.msg import (
    AgentAction,
    AgentEmbedding,
    AgentObservation,
    ModelUpdate,
    OpponentAction,
    OpponentEpisode,
    OpponentObservation,
)
from liom_msgs_py import run_node, topics
from liom_msgs_py.parameters import declare_number
from liom_trainer.bags import BagWriter

__all__ = ['RECORDABLE', 'RecorderNode', 'main']

RECORDABLE: dict[str, tuple[Any, Any]] = {
    topics.AGENT_OBSERVATION: (AgentObservation, topics.stream_qos),
    topics.AGENT_ACTION: (AgentAction, topics.answer_qos),
    topics.AGENT_EMBEDDING: (AgentEmbedding, topics.answer_qos),
    topics.OPPONENT_OBSERVATION: (OpponentObservation, topics.stream_qos),
    topics.OPPONENT_ACTION: (OpponentAction, topics.stream_qos),
    topics.OPPONENT_EPISODE: (OpponentEpisode, topics.stream_qos),
    topics.MODEL: (ModelUpdate, topics.model_qos),
}
"""Topic (relative to an arena, or absolute) -> (message type, QoS of its publisher)."""


def _free_bag_path(bag_dir: Path) -> Path:
    """``liom_<date>_<time>`` in ``bag_dir``, with a suffix if a recorder restarted within the second."""
    stem = time.strftime('liom_%Y%m%d_%H%M%S')
    path, suffix = bag_dir / stem, 1
    while path.exists():
        suffix += 1
        path = bag_dir / f'{stem}_{suffix}'
    return path


class RecorderNode(Node):
    """Writes the chosen topics of the named arenas into one bag."""

    def __init__(self) -> None:
        """Declare the parameters, open the bag, subscribe."""
        super().__init__('recorder_node')
        chosen = list(
            self.declare_parameter(
                'topics', list(RECORDABLE), ParameterDescriptor(description='topics to record')
            ).value
        )
        arenas = list(
            self.declare_parameter(
                'arenas', ['/arena_0'], ParameterDescriptor(description='arena namespaces')
            ).value
        )
        bag_dir = str(
            self.declare_parameter(
                'bag_dir', 'bags', ParameterDescriptor(description='parent directory')
            ).value
        )
        name = str(
            self.declare_parameter(
                'name', '', ParameterDescriptor(description='bag name (default: a timestamp)')
            ).value
        )
        flush_period_s = declare_number(
            self, 'flush_period_s', 1.0, 'seconds between chunk flushes: the most a kill -9 loses'
        )
        if not flush_period_s > 0:
            msg = f"parameter 'flush_period_s' must be positive, got {flush_period_s}"
            raise ValueError(msg)
        unknown = [t for t in chosen if t not in RECORDABLE]
        if unknown:
            msg = f"parameter 'topics': {unknown} are not LIOM topics; choose from {list(RECORDABLE)}"
            raise ValueError(msg)
        if any(not a.startswith('/') for a in arenas):
            msg = f"parameter 'arenas' must list absolute namespaces such as '/arena_0', got {arenas}"
            raise ValueError(msg)
        path = Path(bag_dir) / name if name else _free_bag_path(Path(bag_dir))
        try:
            self.bag = BagWriter(path)
        except FileExistsError as error:
            msg = f"parameter 'name': {error}"
            raise ValueError(msg) from error
        for topic in chosen:
            message_type, qos = RECORDABLE[topic]
            names = [topic] if topic.startswith('/') else [f'{arena}/{topic}' for arena in arenas]
            for full in names:
                self.bag.add_topic(full, f'liom_msgs/msg/{message_type.__name__}', qos())
                self.create_subscription(message_type, full, self._writer(full), qos(), raw=True)
        self.bag.flush()  # the schemas and channels reach the disk before any message
        self.create_timer(flush_period_s, self.bag.flush)
        self.get_logger().info(f'recording {len(self.bag.counts)} topics into {path}')

    def _writer(self, topic: str) -> Any:
        def write(raw: bytes) -> None:
            if not self.bag.closed:
                self.bag.write(topic, self.get_clock().now().nanoseconds, raw)

        return write

    def summary(self) -> dict[str, object]:
        """The bag's path and what it holds."""
        return {'bag': str(self.bag.path), 'messages': dict(self.bag.counts)}


def main(args: list[str] | None = None) -> int:
    """Record until SIGINT or SIGTERM; close the bag; print one ``LIOM_RECORDER`` JSON line."""

    def report(node: RecorderNode, stopped: bool) -> int:
        node.bag.close()
        print('LIOM_RECORDER ' + json.dumps(node.summary(), sort_keys=True), flush=True)
        return 0

    return run_node(
        'recorder_node', RecorderNode, args, exit_code=report, summary=lambda node: node.summary()
    )


if __name__ == '__main__':
    raise SystemExit(main())
