import pytest

from liom_trainer.link_impairment import Impairment, without_udp_checksum


def _frame(protocol: int, flags_and_offset: int, checksum: bytes = b'\xab\xcd') -> bytes:
    ethernet = bytes(12) + b'\x08\x00'
    ip = (
        bytes([0x45, 0, 0, 28, 0, 0])
        + flags_and_offset.to_bytes(2, 'big')
        + bytes([64, protocol])
        + bytes(10)
    )
    udp = b'\x1f\x90\x27\x0f\x00\x08' + checksum
    return ethernet + ip + udp + b'data'


def test_a_whole_ipv4_udp_datagram_loses_its_checksum_and_nothing_else():
    frame = _frame(17, 0)
    cleared = without_udp_checksum(frame)
    assert len(cleared) == len(frame)
    assert cleared[14 + 20 + 6 : 14 + 20 + 8] == b'\x00\x00'
    assert cleared[: 14 + 20 + 6] == frame[: 14 + 20 + 6]
    assert cleared[14 + 20 + 8 :] == frame[14 + 20 + 8 :]


@pytest.mark.parametrize(
    'frame',
    [
        _frame(6, 0),  # TCP
        _frame(17, 0x2000),  # first fragment of a larger datagram: checksummed in full
        _frame(17, 0x0010),  # a later fragment: no UDP header at all
        bytes(12) + b'\x08\x06' + bytes(28),  # ARP
    ],
)
def test_other_frames_pass_unchanged(frame):
    assert without_udp_checksum(frame) == frame


@pytest.mark.parametrize(('loss', 'delay_s'), [(-0.1, 0.0), (1.0, 0.0), (0.1, -1.0)])
def test_an_impossible_impairment_is_refused(loss, delay_s):
    with pytest.raises(ValueError, match='0 <= loss < 1 and delay >= 0'):
        Impairment(loss, delay_s)
