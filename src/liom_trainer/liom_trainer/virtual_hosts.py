"""Hosts on one machine: network namespaces joined into one subnet, for tests of a spread graph.

Each host is a network namespace with one interface (``eth0``, ``10.<net>.<k + 1>/24``, a
multicast route, so DDS discovery runs as on a LAN) whose veth peer is joined with the others'
by a kernel bridge, or, with an :class:`~liom_trainer.link_impairment.Impairment`, by the
user-space hub of :mod:`liom_trainer.link_impairment`. A process runs on a host through
:meth:`VirtualHosts.command` (``ip netns exec``); :meth:`VirtualHosts.partition` cuts a host
off the subnet (its link goes down) until :meth:`VirtualHosts.heal`.

The graph's processes need :data:`DDS_ENVIRONMENT`: discovery beyond localhost, and DDS over UDP
only, since Fast DDS's shared-memory transport, which it picks between processes of one machine,
crosses namespaces and would bypass the links under test.

Needs root and ``ip`` (iproute2); :func:`unavailable` says why they cannot be made here.
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from liom_trainer.link_impairment import Impairment

__all__ = ['DDS_ENVIRONMENT', 'VirtualHosts', 'unavailable']

DDS_ENVIRONMENT = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
"""Environment variables of every process on the hosts (see the module docstring)."""


def _ip(*argv: str, check: bool = True) -> None:
    ip = shutil.which('ip')
    if ip is None:
        msg = 'no ip command (iproute2)'
        raise RuntimeError(msg)
    subprocess.run([ip, *argv], check=check, capture_output=True, text=True)


def unavailable() -> str | None:
    """Why network namespaces cannot be made here (``None``: they can)."""
    if shutil.which('ip') is None:
        return 'no ip command (iproute2)'
    if os.geteuid() != 0:
        return 'network namespaces need root'
    probe = f'liomprobe{os.getpid()}'
    try:
        _ip('netns', 'add', probe)
    except subprocess.CalledProcessError as error:
        return f'ip netns add failed: {error.stderr.strip()}'
    _ip('netns', 'del', probe)
    return None


class VirtualHosts:
    """``count`` hosts in one subnet; a context manager that removes them on exit."""

    def __init__(self, count: int, impairment: Impairment | None = None, tag: str | None = None) -> None:
        """Describe the hosts; they are made by ``__enter__``.

        Args:
            count: Number of hosts (1 to 200).
            impairment: Loss and delay of every host's link; ``None``: a kernel bridge.
            tag: Short name (at most 8 characters) that keeps these hosts' interfaces apart from
                others' (default: random).
        """
        if not 1 <= count <= 200:
            msg = f'VirtualHosts needs 1 to 200 hosts, got {count}'
            raise ValueError(msg)
        self.count = count
        self.impairment = impairment
        self.tag = tag or secrets.token_hex(4)
        if len(self.tag) > 8:  # interface names have at most 15 characters
            msg = f'a VirtualHosts tag has at most 8 characters, got {self.tag!r}'
            raise ValueError(msg)
        self.net = 100 + os.getpid() % 150  # 10.<net>.0.0/24: unlikely to meet a real network
        self._hub: subprocess.Popen[str] | None = None
        self._made: list[str] = []
        self.link_report = ''
        """The hub's ``LIOM_LINK`` line after exit (with an impairment)."""

    def namespace(self, host: int) -> str:
        """The network namespace of ``host``."""
        return f'liom{self.tag}h{host}'

    def port(self, host: int) -> str:
        """The machine-side end of ``host``'s link (what a partition takes down)."""
        return f'lv{self.tag}p{host}'

    def address(self, host: int) -> str:
        """``host``'s IPv4 address."""
        return f'10.{self.net}.0.{host + 1}'

    def command(self, host: int, argv: Sequence[str]) -> list[str]:
        """``argv`` to be run on ``host``."""
        return ['ip', 'netns', 'exec', self.namespace(host), *argv]

    def partition(self, host: int) -> None:
        """Cut ``host`` off the others: its link goes down (frames in flight are lost)."""
        _ip('link', 'set', self.port(host), 'down')

    def heal(self, host: int) -> None:
        """Bring ``host``'s link back up."""
        _ip('link', 'set', self.port(host), 'up')

    def __enter__(self) -> VirtualHosts:
        """Make the hosts and join them; on failure, remove what was made."""
        try:
            self._make()
        except BaseException:
            self._remove()
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        """Stop the hub and remove the hosts (their processes should have stopped first)."""
        self._remove()

    def _make(self) -> None:
        bridge = f'lb{self.tag}'
        if self.impairment is None:
            _ip('link', 'add', bridge, 'type', 'bridge')
            self._made.append(f'link:{bridge}')
            _ip('link', 'set', bridge, 'up')
        for host in range(self.count):
            namespace, port = self.namespace(host), self.port(host)
            _ip('netns', 'add', namespace)
            self._made.append(f'netns:{namespace}')
            _ip('link', 'add', port, 'type', 'veth', 'peer', 'name', 'eth0', 'netns', namespace)
            self._made.append(f'link:{port}')
            if self.impairment is None:
                _ip('link', 'set', port, 'master', bridge)
            _ip('link', 'set', port, 'up')
            _ip('-n', namespace, 'addr', 'add', f'{self.address(host)}/24', 'dev', 'eth0')
            _ip('-n', namespace, 'link', 'set', 'eth0', 'up')
            _ip('-n', namespace, 'link', 'set', 'lo', 'up')
            _ip('-n', namespace, 'route', 'add', '224.0.0.0/4', 'dev', 'eth0')
        if self.impairment is not None:
            self._hub = subprocess.Popen(
                [
                    sys.executable,
                    '-m',
                    'liom_trainer.link_impairment',
                    '--ports',
                    *(self.port(host) for host in range(self.count)),
                    '--loss',
                    str(self.impairment.loss),
                    '--delay-ms',
                    str(self.impairment.delay_s * 1000.0),
                ],
                stdout=subprocess.PIPE,
                text=True,
                cwd=Path.cwd(),
            )
            assert self._hub.stdout is not None
            ready = self._hub.stdout.readline()
            if ready.strip() != 'LIOM_LINK_READY':
                msg = f'the link hub did not start: {ready!r}'
                raise RuntimeError(msg)

    def _remove(self) -> None:
        if self._hub is not None:
            self._hub.terminate()
            output, _ = self._hub.communicate(timeout=30)
            self.link_report = next(
                (line for line in output.splitlines() if line.startswith('LIOM_LINK ')), ''
            )
            self._hub = None
        for made in reversed(self._made):
            kind, name = made.split(':', 1)
            # A namespace lives on while a process is in it: its veth pair is deleted on its own.
            _ip(kind, 'del', name, check=False)
        self._made.clear()
