"""Tests of liom_trainer.bag_recovery: bags whose recorder was killed, rebuilt from their chunks."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from tests.rollout_messages import ARENA, keys

from liom_msgs_py import (
    AgentActionBatch,
    AgentObservationBatch,
    encode_agent_action,
    encode_agent_observation,
    topics,
)
from liom_trainer.bag_recovery import RecoveryError, recover_bag, scan_mcap
from liom_trainer.bags import BagWriter, message_counts, read_messages
from liom_trainer.cli import main

OBSERVATION = f'{ARENA}/{topics.AGENT_OBSERVATION}'
ACTION = f'{ARENA}/{topics.AGENT_ACTION}'


def _messages(start: int, count: int) -> list[tuple[str, int, bytes]]:
    """(topic, stamp, CDR) of ``count`` ticks and answers from tick ``start`` on."""
    out = []
    no = np.zeros(2, np.bool_)
    for t in range(start, start + count):
        tick = keys([0, 1], [0, 0], [t, t])
        observation = np.full((2, 13), t, np.float32)
        batch = AgentObservationBatch(ARENA, tick, observation, np.full(2, -t, np.float32), no, no)
        out.append((OBSERVATION, 2 * t, serialize_message(encode_agent_observation(batch, 2 * t))))
        answer = AgentActionBatch(ARENA, tick, np.full((2, 1), t % 5, np.int32))
        out.append((ACTION, 2 * t + 1, serialize_message(encode_agent_action(answer, 2 * t + 1))))
    return out


class _Recording:
    """A bag being written in stretches, each flushed, then one more stretch left unflushed."""

    def __init__(self, root: Path) -> None:
        self.bag = BagWriter(root / 'live')
        self.bag.add_topic(OBSERVATION, 'liom_msgs/msg/AgentObservation', topics.stream_qos())
        self.bag.add_topic(ACTION, 'liom_msgs/msg/AgentAction', topics.answer_qos())
        self.bag.flush()
        self.flushed: list[tuple[str, int, bytes]] = []
        self.ends: list[int] = []
        """File size after each flush."""

    def write(self, messages: list[tuple[str, int, bytes]], flush: bool) -> None:
        for topic, stamp, raw in messages:
            self.bag.write(topic, stamp, raw)
        if flush:
            assert self.bag.flush() == len(messages)
            self.flushed += messages
            self.ends.append(self._mcap().stat().st_size)

    def crash(self, root: Path, cut: int | None = None) -> Path:
        """The bag as a kill -9 leaves it: the file's bytes so far (optionally cut), no metadata."""
        crashed = root / 'crashed'
        crashed.mkdir(parents=True)
        data = self._mcap().read_bytes()
        (crashed / 'crashed.mcap').write_bytes(data if cut is None else data[:cut])
        return crashed

    def _mcap(self) -> Path:
        return next((self.bag.path).glob('*.mcap'))


def _three_stretches(tmp_path: Path) -> _Recording:
    recording = _Recording(tmp_path)
    recording.write(_messages(0, 30), flush=True)
    recording.write(_messages(30, 20), flush=True)
    recording.write(_messages(50, 10), flush=False)  # still in memory when the recorder dies
    return recording


def _offered(connection: Any) -> Any:
    """The first QoS profile a rosbag2 connection was offered with."""
    return connection.ext.offered_qos_profiles[0]


def _read_back(bag: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.highlevel import AnyReader

    from liom_trainer.bags import liom_typestore

    with AnyReader([bag], default_typestore=liom_typestore()) as reader:
        return [(c.topic, stamp, bytes(raw)) for c, stamp, raw in reader.messages()]


def test_a_killed_recorder_loses_only_what_it_had_not_flushed(tmp_path):
    recording = _three_stretches(tmp_path)
    crashed = recording.crash(tmp_path)
    with pytest.raises(Exception, match='metadata'):
        message_counts(crashed)  # what the crash leaves: no reader opens it
    out, scan = recover_bag(crashed)
    assert out == tmp_path / 'crashed-recovered'
    assert not scan.complete
    assert scan.chunks == 3  # schemas and channels, then the two flushed stretches
    assert scan.damaged_chunks == 0
    assert _read_back(out) == recording.flushed
    assert message_counts(out) == {OBSERVATION: 50, ACTION: 50}
    # Every message decodes, and the QoS the topics were offered with survives.
    assert [m.message.step[0] for m in read_messages(out, [OBSERVATION])] == list(range(50))
    from rosbags.highlevel import AnyReader

    from liom_trainer.bags import liom_typestore

    with AnyReader([out], default_typestore=liom_typestore()) as reader:
        offered = {c.topic: _offered(c) for c in reader.connections}
    recording.bag.close()
    with AnyReader([recording.bag.path], default_typestore=liom_typestore()) as reader:
        assert offered == {c.topic: _offered(c) for c in reader.connections}


def _chunk_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of every chunk record of an MCAP file, read from its framing."""
    offset, spans = 8, []
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, offset)
        if offset + 9 + length > len(data):
            break
        if opcode == 0x06:
            spans.append((offset, offset + 9 + length))
        offset += 9 + length
    return spans


@pytest.mark.parametrize(
    ('where', 'kept'),
    [
        ('inside the first stretch', 0),
        ('after the first stretch', 60),
        ('inside the second stretch', 60),
        ('after the second stretch', 100),
        ('inside the next record head', 100),
    ],
)
def test_a_file_cut_anywhere_gives_back_every_complete_chunk_before_the_cut(tmp_path, where, kept):
    recording = _three_stretches(tmp_path)
    (_, _), (first, first_end), (second, second_end) = _chunk_spans(
        recording.crash(tmp_path / 'a').joinpath('crashed.mcap').read_bytes()
    )
    cut, unread = {
        'inside the first stretch': ((first + first_end) // 2, (first + first_end) // 2 - first),
        'after the first stretch': (first_end, None),
        'inside the second stretch': ((second + second_end) // 2, (second + second_end) // 2 - second),
        'after the second stretch': (second_end, None),
        'inside the next record head': (second_end + 5, 5),
    }[where]
    crashed = recording.crash(tmp_path, cut)
    scan = scan_mcap(crashed)
    assert len(scan.messages) == kept
    assert not scan.complete
    if unread is not None:  # a cut at a chunk's end may still leave its message index records
        assert scan.unread_bytes == unread
    if kept:
        out, _ = recover_bag(crashed)
        assert _read_back(out) == recording.flushed[:kept]


def test_a_cut_before_the_first_chunk_has_nothing_to_recover(tmp_path):
    recording = _three_stretches(tmp_path)
    crashed = recording.crash(tmp_path, 40)
    with pytest.raises(RecoveryError, match='no complete chunk with the bag topics; nothing to recover'):
        recover_bag(crashed)


def test_a_damaged_chunk_is_skipped_and_counted(tmp_path):
    recording = _three_stretches(tmp_path)
    crashed = recording.crash(tmp_path)
    mcap = crashed / 'crashed.mcap'
    data = bytearray(mcap.read_bytes())
    # The first stretch's chunk: after the record head, its uncompressed size sits at +16.
    start, _ = _chunk_spans(bytes(data))[1]
    struct.pack_into('<Q', data, start + 9 + 16, 12345)
    mcap.write_bytes(bytes(data))
    out, scan = recover_bag(crashed)
    assert scan.damaged_chunks == 1
    assert _read_back(out) == recording.flushed[60:]


def test_a_finished_bag_scans_complete_with_every_message(tmp_path):
    recording = _three_stretches(tmp_path)
    recording.bag.close()
    scan = scan_mcap(recording.bag.path)
    assert scan.complete
    assert scan.unread_bytes == 0
    assert len(scan.messages) == 120


def test_recovery_refuses_what_is_not_an_mcap_file_and_never_overwrites(tmp_path):
    (tmp_path / 'text').mkdir()
    (tmp_path / 'text' / 'text.mcap').write_bytes(b'not a bag at all')
    with pytest.raises(RecoveryError, match='is not an MCAP file'):
        recover_bag(tmp_path / 'text')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(RecoveryError, match=r'expected one \.mcap file in the bag, found none'):
        recover_bag(tmp_path / 'empty')
    recording = _three_stretches(tmp_path)
    crashed = recording.crash(tmp_path)
    (tmp_path / 'taken').mkdir()
    with pytest.raises(RecoveryError, match='recovery never overwrites a bag'):
        recover_bag(crashed, tmp_path / 'taken')


def test_recover_bag_command_prints_the_counts_and_where_the_bag_went(tmp_path, capsys):
    recording = _three_stretches(tmp_path)
    crashed = recording.crash(tmp_path)
    assert main(['recover-bag', str(crashed), '--out', str(tmp_path / 'fixed')]) == 0
    out = capsys.readouterr().out
    assert f'{OBSERVATION}: 50 messages' in out
    assert f'{ACTION}: 50 messages' in out
    assert 'cut off:' in out
    assert f'wrote {tmp_path / "fixed"}' in out
    shutil.rmtree(tmp_path / 'fixed')
    assert main(['recover-bag', str(tmp_path / 'nothing')]) == 2
    assert 'expected one .mcap file in the bag' in capsys.readouterr().err
