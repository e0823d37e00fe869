"""Test helper process: republishes every liom_msgs type from echo/in/<Type> to echo/out/<Type>."""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from liom_msgs import msg as liom
from liom_msgs_py import topics

TYPES = (
    'AgentObservation',
    'AgentAction',
    'AgentEmbedding',
    'OpponentObservation',
    'OpponentAction',
    'OpponentEpisode',
    'Tensor',
    'ModelUpdate',
)


class EchoNode(Node):
    """Echoes each message it receives, unchanged, on the matching output topic."""

    def __init__(self) -> None:
        super().__init__('echo_node')
        qos = topics.stream_qos()
        for name in TYPES:
            msg_type = getattr(liom, name)
            publisher = self.create_publisher(msg_type, f'echo/out/{name}', qos)
            self.create_subscription(msg_type, f'echo/in/{name}', publisher.publish, qos)


def main() -> None:
    """Spin until SIGINT or SIGTERM."""
    rclpy.init()
    node = None
    try:
        node = EchoNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
