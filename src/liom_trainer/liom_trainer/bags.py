"""Bags of LIOM topics with rosbags: the liom_msgs types, an MCAP writer fed raw CDR, a reader.

The recorder writes the bytes each subscription received (``raw=True``), with no
re-serialisation, together with the topic's QoS as rosbag2 metadata, so ``ros2 bag play``
offers the topics as they were offered live (the model topic transient-local). Reading goes
through rosbags as well: :func:`read_messages` yields deserialised messages in time order.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ['BagWriter', 'RecordedMessage', 'liom_typestore', 'message_counts', 'read_messages']

MESSAGES = (
    'AgentAction',
    'AgentEmbedding',
    'AgentObservation',
    'ModelUpdate',
    'OpponentAction',
    'OpponentEpisode',
    'OpponentObservation',
    'Tensor',
)
"""The liom_msgs message types a bag may hold."""


def _definitions() -> Path:
    """Directory of the installed liom_msgs ``.msg`` files (venv prefix or colcon install)."""
    import liom_msgs

    # <prefix>/lib/pythonX.Y/site-packages/liom_msgs/__init__.py -> <prefix>/share/liom_msgs/msg
    candidates = [Path(liom_msgs.__file__).resolve().parents[4] / 'share' / 'liom_msgs' / 'msg']
    candidates += [
        Path(prefix) / 'share' / 'liom_msgs' / 'msg'
        for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
        if prefix
    ]
    for candidate in candidates:
        if (candidate / 'AgentObservation.msg').is_file():
            return candidate
    msg = f'the liom_msgs message definitions are not installed (looked in {[str(c) for c in candidates]})'
    raise FileNotFoundError(msg)


def liom_typestore() -> Typestore:
    """The ROS 2 Jazzy typestore with every liom_msgs message registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    folder = _definitions()
    types: dict[str, Any] = {}
    for name in MESSAGES:
        types.update(get_types_from_msg((folder / f'{name}.msg').read_text(), f'liom_msgs/msg/{name}'))
    store.register(types)
    return store


def _rosbags_qos(profile: QoSProfile) -> Qos:
    """The rosbags form of an rclpy QoS profile (what ``ros2 bag play`` will offer)."""
    zero = QosTime(0, 0)
    return Qos(
        history=QosHistory.KEEP_ALL if profile.history == HistoryPolicy.KEEP_ALL else QosHistory.KEEP_LAST,
        depth=profile.depth,
        reliability=QosReliability.RELIABLE
        if profile.reliability == ReliabilityPolicy.RELIABLE
        else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL
        if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else QosDurability.VOLATILE,
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )


class BagWriter:
    """An MCAP rosbag2 bag being written; :meth:`close` finishes it (metadata, index).

    Raises:
        FileExistsError: ``path`` exists (a bag is never overwritten).
    """

    def __init__(self, path: Path) -> None:
        if path.exists():
            msg = f'{path} exists; a bag is never overwritten'
            raise FileExistsError(msg)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.typestore = liom_typestore()
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, qos: QoSProfile) -> None:
        """Declare a topic (``liom_msgs/msg/Name``) and the QoS it is offered with."""
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=[_rosbags_qos(qos)]
        )
        self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, raw: bytes) -> None:
        """Append one message's CDR bytes."""
        self._writer.write(self._connections[topic], stamp_ns, raw)
        self.counts[topic] += 1

    def flush(self) -> int:
        """Close the open chunk and hand the file its bytes; return the messages that were in it.

        What is flushed survives the recorder's death: :mod:`liom_trainer.bag_recovery` reads
        every complete chunk of an unfinished file. rosbags has no public flush; this relies on its
        MCAP writer (the version is pinned) closing a chunk when asked, as it does every 1 MiB.
        """
        storage = self._writer.storage
        if self.closed or not isinstance(storage, McapWriter) or not storage.chunk.bio.tell():
            return 0
        pending = sum(len(messages) for messages in storage.chunk.msgs.values())
        storage.close_chunk()
        storage.bio.flush()
        return pending

    def close(self) -> None:
        """Finish the bag (idempotent)."""
        if not self.closed:
            self.closed = True
            self._writer.close()


@dataclass(frozen=True)
class RecordedMessage:
    """One message read back from a bag."""

    topic: str
    msgtype: str
    stamp_ns: int
    message: Any


def read_messages(
    path: Path,
    topics: list[str] | None = None,
    on_undecodable: Callable[[str, str], None] | None = None,
) -> Iterator[RecordedMessage]:
    """Messages of ``path`` (all topics, or those named) in time order, deserialised.

    Args:
        path: The bag's directory.
        topics: Topics to read; ``None``: all of them.
        on_undecodable: Called with (topic, error) for a record whose bytes are not a valid message
            of its type, which is then skipped; ``None``: such a record raises ``AnyReaderError``.
    """
    with AnyReader([path], default_typestore=liom_typestore()) as reader:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        for connection, stamp, raw in reader.messages(connections=connections):
            try:
                message = reader.deserialize(raw, connection.msgtype)
            except AnyReaderError as error:
                if on_undecodable is None:
                    raise
                on_undecodable(connection.topic, str(error))
                continue
            yield RecordedMessage(connection.topic, connection.msgtype, stamp, message)


def message_counts(path: Path) -> Mapping[str, int]:
    """Messages per topic according to the bag's metadata."""
    with AnyReader([path], default_typestore=liom_typestore()) as reader:
        return {c.topic: c.msgcount for c in reader.connections}
