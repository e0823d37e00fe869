"""A lossy, slow link in user space: an Ethernet hub that drops and delays frames.

``tc netem`` is how one impairs a link on Linux, but it needs the kernel's ``sch_netem``, which
some kernels (containers' and micro-VMs' among them) leave out. This hub does the same job for
hosts in network namespaces (:mod:`liom_trainer.virtual_hosts`): it owns the host side of every
host's veth pair, and every frame that arrives on one port is sent out of each other port after
``delay_s``, or dropped there with probability ``loss`` (independently per port, as a lossy link
per host would). With loss and delay 0 it behaves as a plain hub.

A veth leaves the UDP checksum of an outgoing datagram to the "hardware" (checksum offload), and
a frame picked up from it by a packet socket still has the partial sum in its place; sent on as
it is, the receiving host drops it. IPv4 lets a sender omit the UDP checksum (zero), so the hub
clears it in every unfragmented IPv4 UDP datagram it forwards (a fragmented one was
checksummed in full before it was cut).

Run as ``python -m liom_trainer.link_impairment --ports IF [IF ...] --loss P --delay-ms D``
(root: raw packet sockets). SIGINT or SIGTERM stops it; it then prints one ``LIOM_LINK`` JSON
line with the frames forwarded and dropped.
"""

from __future__ import annotations

import argparse
import heapq
import json
import select
import signal
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import FrameType

import numpy as np

__all__ = ['Impairment', 'LinkHub', 'main', 'without_udp_checksum']

_ETH_P_ALL = 0x0003
_MAX_FRAME = 65_535
_SOCKET_BUFFER = 8 * 1024 * 1024
_SO_SNDBUFFORCE, _SO_RCVBUFFORCE = 32, 33
"""Linux's (root only: past net.core.rmem_max); Python's socket module does not name them."""
_ETHERNET_HEADER = 14


def without_udp_checksum(frame: bytes) -> bytes:
    """``frame`` with its UDP checksum set to 0 (none) if it is a whole IPv4 UDP datagram."""
    ip = _ETHERNET_HEADER
    if len(frame) < ip + 20 or frame[12:14] != b'\x08\x00' or frame[ip + 9] != 17:
        return frame
    if int.from_bytes(frame[ip + 6 : ip + 8], 'big') & 0x3FFF:  # more fragments, or an offset
        return frame
    checksum = ip + 4 * (frame[ip] & 0x0F) + 6
    if len(frame) < checksum + 2:
        return frame
    return frame[:checksum] + b'\x00\x00' + frame[checksum + 2 :]


@dataclass(frozen=True)
class Impairment:
    """What a link does to each frame: lose it with probability ``loss``, else delay it."""

    loss: float = 0.0
    """Probability that a frame is dropped on its way to one port."""
    delay_s: float = 0.0
    """Added one-way delay of every frame, seconds."""

    def __post_init__(self) -> None:
        """Refuse values no link has.

        Raises:
            ValueError: ``loss`` is outside [0, 1) or ``delay_s`` is negative.
        """
        if not 0.0 <= self.loss < 1.0 or not self.delay_s >= 0.0:
            msg = f'an impairment needs 0 <= loss < 1 and delay >= 0, got {self.loss}, {self.delay_s}'
            raise ValueError(msg)


@dataclass
class LinkHub:
    """Forwards frames between raw packet sockets, one per port, with an :class:`Impairment`."""

    ports: Sequence[str]
    impairment: Impairment
    seed: int = 0
    forwarded: int = 0
    dropped: int = 0
    _sockets: list[socket.socket] = field(default_factory=list)
    _queue: list[tuple[float, int, int, bytes]] = field(default_factory=list)
    """(due time, sequence number, port index, frame): a min-heap on the due time."""

    def open(self) -> None:
        """Open one packet socket per port (the ports must exist and be up)."""
        for port in self.ports:
            sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(_ETH_P_ALL))
            # A model update is a burst of hundreds of frames; a default-sized buffer would drop
            # most of a burst before the hub reads it, far beyond the impairment asked for.
            sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, _SOCKET_BUFFER)
            sock.setsockopt(socket.SOL_SOCKET, _SO_SNDBUFFORCE, _SOCKET_BUFFER)
            sock.bind((port, 0))
            sock.setblocking(False)
            self._sockets.append(sock)

    def run(self, stop: dict[str, bool]) -> None:
        """Forward until ``stop['now']`` is set (by a signal handler)."""
        rng = np.random.default_rng(self.seed)
        sequence = 0
        while not stop['now']:
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, port, frame = heapq.heappop(self._queue)
                try:
                    self._sockets[port].send(frame)
                    self.forwarded += 1
                except OSError:  # the port is down (a partition): the frame is lost with it
                    self.dropped += 1
            wait = min(0.05, self._queue[0][0] - now) if self._queue else 0.05
            readable, _, _ = select.select(self._sockets, [], [], max(wait, 0.0))
            for index in [self._sockets.index(sock) for sock in readable]:
                try:
                    frame, address = self._sockets[index].recvfrom(_MAX_FRAME)
                except OSError:
                    continue
                if address[2] == socket.PACKET_OUTGOING:  # what this hub itself sent
                    continue
                frame = without_udp_checksum(frame)
                due = time.monotonic() + self.impairment.delay_s
                for port in range(len(self._sockets)):
                    if port == index:
                        continue
                    if rng.random() < self.impairment.loss:
                        self.dropped += 1
                        continue
                    heapq.heappush(self._queue, (due, sequence, port, frame))
                    sequence += 1

    def close(self) -> None:
        """Close the sockets (frames still queued are dropped)."""
        self.dropped += len(self._queue)
        self._queue.clear()
        for sock in self._sockets:
            sock.close()
        self._sockets.clear()


def main(argv: Sequence[str] | None = None) -> int:
    """Run a hub until SIGINT or SIGTERM; print its ``LIOM_LINK`` line."""
    parser = argparse.ArgumentParser(prog='link_impairment', description=__doc__.splitlines()[0])
    parser.add_argument('--ports', nargs='+', required=True, help='interfaces to join')
    parser.add_argument('--loss', type=float, default=0.0, help='drop probability per frame and port')
    parser.add_argument('--delay-ms', type=float, default=0.0, help='added one-way delay, ms')
    parser.add_argument('--seed', type=int, default=0, help='seed of the drops')
    arguments = parser.parse_args(argv)
    stop = {'now': False}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop['now'] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    hub = LinkHub(arguments.ports, Impairment(arguments.loss, arguments.delay_ms / 1000.0), arguments.seed)
    hub.open()
    print('LIOM_LINK_READY', flush=True)
    try:
        hub.run(stop)
    finally:
        hub.close()
        print('LIOM_LINK ' + json.dumps({'forwarded': hub.forwarded, 'dropped': hub.dropped}), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
