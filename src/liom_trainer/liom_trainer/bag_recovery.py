"""Bags whose recorder died: what their MCAP file still holds, and a complete bag rebuilt from it.

A recorder stopped by SIGKILL (or a power cut) leaves an MCAP file without its summary section and
footer, and no ``metadata.yaml``: no reader opens the bag. The file's data section is still a
sequence of records (opcode u8, length u64, content; MCAP specification), and every chunk the
recorder finished before it died is complete on disk: the recorder closes a chunk at least every
``flush_period_s``. Recovery scans the records in file order, keeps the schemas, channels and
messages of every complete chunk whose checksum holds, stops at the first record the crash cut
short, and writes what it kept into a new bag with rosbags. The damaged bag is left as it is.
"""

from __future__ import annotations

import argparse
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import decompress
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = ['McapScan', 'RecoveryError', 'add_parser', 'recover_bag', 'scan_mcap']

_MAGIC = b'\x89MCAP0\r\n'
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _DATA_END = 0x03, 0x04, 0x05, 0x06, 0x0F
_RECORD_HEAD = struct.Struct('<BQ')


class RecoveryError(ValueError):
    """The file is not an MCAP file, or holds nothing that can be recovered."""


@dataclass(frozen=True)
class _Schema:
    name: str
    encoding: str
    data: str


@dataclass(frozen=True)
class _Channel:
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class McapScan:
    """What the data section of an MCAP file holds, read in file order."""

    path: Path
    schemas: dict[int, _Schema] = field(default_factory=dict)
    channels: dict[int, _Channel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    """(channel id, log time in ns, payload) of every recovered message."""
    chunks: int = 0
    """Complete chunks read."""
    damaged_chunks: int = 0
    """Complete chunks whose checksum or contents did not hold (skipped)."""
    complete: bool = False
    """The data section ended as a finished file's does: nothing was cut off."""
    unread_bytes: int = 0
    """Bytes after the last complete record (what the crash cut short)."""

    def counts(self) -> dict[str, int]:
        """Recovered messages per topic (every channel listed, with zero if it has none)."""
        counts = {channel.topic: 0 for channel in self.channels.values()}
        for channel_id, _, _ in self.messages:
            if channel_id in self.channels:
                counts[self.channels[channel_id].topic] += 1
        return counts


def scan_mcap(path: Path) -> McapScan:
    """Read every complete record of the MCAP file ``path`` (a bag directory: its ``.mcap``).

    Raises:
        RecoveryError: ``path`` holds no MCAP file, or the file does not start with MCAP's magic.
    """
    file = _mcap_file(path)
    scan = McapScan(file)
    size = file.stat().st_size
    with file.open('rb') as stream:
        if stream.read(len(_MAGIC)) != _MAGIC:
            msg = f'{file} is not an MCAP file (no MCAP magic at its start)'
            raise RecoveryError(msg)
        position = len(_MAGIC)
        for opcode, content in _records(stream, size):
            position += _RECORD_HEAD.size + len(content)
            if opcode == _DATA_END:
                scan.complete = True
                break
            if opcode == _CHUNK:
                _read_chunk(content, scan)
            else:
                _read_record(opcode, content, scan)
        scan.unread_bytes = 0 if scan.complete else size - position
    return scan


def recover_bag(bag: Path, out: Path | None = None) -> tuple[Path, McapScan]:
    """Write the messages that ``bag``'s MCAP file still holds into a new, complete bag.

    Args:
        bag: The damaged bag's directory (or its ``.mcap`` file).
        out: Directory of the new bag; default ``<bag>-recovered`` beside it. Never overwritten.

    Returns:
        The new bag's directory and the scan it was written from.

    Raises:
        RecoveryError: Nothing is recoverable (no MCAP file, no channel, or a schema that cannot
            be read), or ``out`` exists.
    """
    scan = scan_mcap(bag)
    source = bag if bag.is_dir() else bag.parent
    out = source.with_name(source.name + '-recovered') if out is None else out
    if out.exists():
        msg = f'{out} exists; recovery never overwrites a bag (choose another --out)'
        raise RecoveryError(msg)
    if not scan.channels:
        msg = f'{scan.path}: no complete chunk with the bag topics; nothing to recover'
        raise RecoveryError(msg)
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        connections = {}
        for channel_id, channel in sorted(scan.channels.items()):
            schema = scan.schemas.get(channel.schema_id)
            if schema is None or schema.encoding != 'ros2msg':
                found = 'none' if schema is None else repr(schema.encoding)
                msg = f'{scan.path}: topic {channel.topic} needs a ros2msg schema, found {found}'
                raise RecoveryError(msg)
            connections[channel_id] = writer.add_connection(
                channel.topic,
                schema.name,
                msgdef=schema.data,
                rihs01=_type_hash(schema),
                serialization_format=channel.message_encoding,
                offered_qos_profiles=parse_qos(channel.metadata.get('offered_qos_profiles', '')),
            )
        for channel_id, stamp, payload in sorted(scan.messages, key=lambda m: m[1]):
            if channel_id in connections:
                writer.write(connections[channel_id], stamp, payload)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return out, scan


def _run(arguments: argparse.Namespace) -> int:
    out, scan = recover_bag(arguments.bag, arguments.out)
    state = (
        'complete (nothing was cut off)'
        if scan.complete
        else f'cut off: {scan.unread_bytes} bytes after the last complete record'
    )
    print(f'{scan.path}: {state}; {scan.chunks} chunks read, {scan.damaged_chunks} damaged ones skipped')
    for topic, count in sorted(scan.counts().items()):
        print(f'  {topic}: {count} messages')
    print(f'wrote {out}')
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom recover-bag``."""
    parser = commands.add_parser(
        'recover-bag', help='rebuild a complete bag from one whose recorder died (kill -9, power cut)'
    )
    parser.add_argument('bag', type=Path, help='the damaged bag directory (or its .mcap file)')
    parser.add_argument(
        '--out', type=Path, default=None, help='directory of the recovered bag (default: BAG-recovered)'
    )
    parser.set_defaults(run=_run)


def _mcap_file(path: Path) -> Path:
    if path.is_file():
        return path
    files = sorted(path.glob('*.mcap')) if path.is_dir() else []
    if len(files) != 1:
        found = 'none' if not files else ', '.join(f.name for f in files)
        msg = f'{path}: expected one .mcap file in the bag, found {found}'
        raise RecoveryError(msg)
    return files[0]


def _records(stream: BinaryIO, size: int) -> Iterator[tuple[int, bytes]]:
    """(opcode, content) of each complete record; stops where a record runs past the end."""
    position = stream.tell()
    while position + _RECORD_HEAD.size <= size:
        opcode, length = _RECORD_HEAD.unpack(stream.read(_RECORD_HEAD.size))
        if position + _RECORD_HEAD.size + length > size:
            return
        yield opcode, stream.read(length)
        position += _RECORD_HEAD.size + length


def _read_chunk(content: bytes, scan: McapScan) -> None:
    reader = _Fields(content)
    try:
        reader.skip(16)  # message start and end times
        uncompressed_size = reader.uint64()
        crc = reader.uint32()
        compression = reader.string()
        # rosbags' own decompression and size and checksum checks (any MCAP compression).
        records = decompress(reader.sized(8), compression, uncompressed_size, crc)
        inner = _Fields(records)
        parsed: list[tuple[int, bytes]] = []
        while not inner.done:
            opcode, length = inner.uint8(), inner.uint64()
            parsed.append((opcode, inner.take(length)))
    except (ValueError, ReaderError):
        scan.damaged_chunks += 1
        return
    for opcode, record in parsed:
        _read_record(opcode, record, scan)
    scan.chunks += 1


def _read_record(opcode: int, content: bytes, scan: McapScan) -> None:
    reader = _Fields(content)
    if opcode == _SCHEMA:
        schema_id = reader.uint16()
        name, encoding = reader.string(), reader.string()
        scan.schemas[schema_id] = _Schema(name, encoding, reader.sized(4).decode())
    elif opcode == _CHANNEL:
        channel_id, schema_id = reader.uint16(), reader.uint16()
        topic, encoding = reader.string(), reader.string()
        pairs = _Fields(reader.sized(4))
        metadata = {}
        while not pairs.done:
            key = pairs.string()
            metadata[key] = pairs.string()
        scan.channels[channel_id] = _Channel(schema_id, topic, encoding, metadata)
    elif opcode == _MESSAGE:
        channel_id = reader.uint16()
        reader.skip(4)  # sequence
        log_time = reader.uint64()
        reader.skip(8)  # publish time
        scan.messages.append((channel_id, log_time, reader.rest()))


def _type_hash(schema: _Schema) -> str:
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(schema.data, schema.name))
    return store.hash_rihs01(schema.name)


class _Fields:
    """Little-endian fields read one after another from a record's bytes."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.offset = 0

    @property
    def done(self) -> bool:
        return self.offset >= len(self.data)

    def take(self, length: int) -> bytes:
        if self.offset + length > len(self.data):
            msg = f'a field of {length} bytes runs past the record ({len(self.data) - self.offset} left)'
            raise ValueError(msg)
        out = self.data[self.offset : self.offset + length]
        self.offset += length
        return out

    def skip(self, length: int) -> None:
        self.take(length)

    def uint8(self) -> int:
        return int(self.take(1)[0])

    def uint16(self) -> int:
        return int.from_bytes(self.take(2), 'little')

    def uint32(self) -> int:
        return int.from_bytes(self.take(4), 'little')

    def uint64(self) -> int:
        return int.from_bytes(self.take(8), 'little')

    def string(self) -> str:
        return self.sized(4).decode()

    def sized(self, width: int) -> bytes:
        return self.take(int.from_bytes(self.take(width), 'little'))

    def rest(self) -> bytes:
        return self.take(len(self.data) - self.offset)
