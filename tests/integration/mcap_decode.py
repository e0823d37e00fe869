"""Decode every message of an MCAP file with Foxglove's decoder alone, and print them as JSON lines.

``python mcap_decode.py FILE.mcap`` reads FILE with ``mcap`` and ``mcap-ros2-support`` only: the
message definitions come from the schemas the file embeds, never from ``.msg`` files, and nothing of
the project, rclpy or rosbags is imported (the last line lists what decoding imported, for the test
that runs this script to check). Each message prints as ``{"topic", "schema", "fields"}``.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

WATCHED = ('liom', 'rclpy', 'rosbags', 'rosidl', 'tests')
"""Module prefixes the decoding path must not import."""


def plain(value: Any) -> Any:
    """A decoded value as JSON-ready data: messages as objects of their fields, arrays as lists."""
    if hasattr(value, '__slots__') and hasattr(value, '_type'):
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, bytes | bytearray):
        return list(value)
    if hasattr(value, 'tolist'):  # array.array of a primitive sequence
        return value.tolist()
    return value


def main(path: str) -> None:
    """Print every message of ``path``, then the watched modules that decoding imported."""
    before = set(sys.modules)
    with open(path, 'rb') as stream:  # noqa: PTH123  (the script keeps to the standard library and mcap)
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            if schema is None:  # a ROS 2 message is never schemaless; the test fails on this line
                print(json.dumps({'topic': channel.topic, 'schema': None, 'encoding': None}))
                continue
            record = {'topic': channel.topic, 'schema': schema.name, 'encoding': schema.encoding}
            print(json.dumps({**record, 'fields': plain(decoded)}))
    imported = sorted(m for m in set(sys.modules) - before if m.startswith(WATCHED))
    print(json.dumps({'imported': imported}))


if __name__ == '__main__':
    main(sys.argv[1])
