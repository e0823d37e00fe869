"""The graph spread over hosts (network namespaces on one machine), DDS discovering over their subnet.

Online training: the trainer on host 0, arena k's env and agent nodes on host k + 1; with one
arena host cut off for 10 s the trainer keeps learning from the other, and the healed arena
resumes. Execution: an env node and its agent on two hosts whose links lose 5% of the frames and
add 20 ms each way play all their episodes.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from liom_msgs_py.spinning import STATUS_TAG
from liom_trainer.launch import initial_checkpoint, parse_launch, profile_commands, start_order
from liom_trainer.link_impairment import Impairment
from liom_trainer.processes import ProcessGroup, summary_line
from liom_trainer.virtual_hosts import DDS_ENVIRONMENT, VirtualHosts, unavailable

pytestmark = [
    pytest.mark.ros,
    pytest.mark.skipif(unavailable() is not None, reason=f'virtual hosts: {unavailable()}'),
]

LOSSY_LINKS_PROFILE = Path(__file__).resolve().parents[2] / 'src/liom_msgs/config/fastdds_lossy_links.xml'
"""The Fast DDS settings README recommends for lossy links (datagrams below the MTU)."""
HOST_OF = {'trainer': 0, 'env0': 1, 'agent0': 1, 'env1': 2, 'agent1': 2}


@contextmanager
def _training(
    hosts: VirtualHosts,
    domain: int,
    tmp_path: Path,
    steps: str,
    copies: int,
) -> Iterator[ProcessGroup]:
    arguments = parse_launch(
        [
            'train',
            '--arenas',
            '2',
            '--copies',
            str(copies),
            '--steps',
            steps,
            '--run-dir',
            str(tmp_path / 'run'),
        ]
    )
    arguments.status_every = 0.5
    arguments.checkpoint = initial_checkpoint(arguments)
    commands = profile_commands(arguments)
    environment = {**os.environ, 'ROS_DOMAIN_ID': str(domain), **DDS_ENVIRONMENT}
    with ProcessGroup(log_dir=tmp_path / 'logs', env=environment, grace_s=10.0) as group:
        for name in start_order(commands):
            group.start(name, hosts.command(HOST_OF[name], commands[name]))
        yield group


def _trainer_status(group: ProcessGroup) -> dict[str, Any]:
    output = group.processes['trainer'].output()
    return summary_line(output[: output.rfind('\n') + 1], STATUS_TAG) or {'received': {}, 'updates': 0}


def _received(status: dict[str, Any], arena: str) -> int:
    return int(status['received'].get(f'{arena}/agent/action', 0))


def _wait_for(group: ProcessGroup, condition: Callable[[dict[str, Any]], bool], what: str) -> dict[str, Any]:
    """The trainer's first status for which ``condition`` holds (300 s: a fault path only)."""
    deadline = time.monotonic() + 300
    while True:
        status = _trainer_status(group)
        if condition(status):
            return status
        crashed = {n: p.returncode() for n, p in group.processes.items() if p.returncode() not in (None, 0)}
        assert not crashed, f'{crashed} while waiting for {what}'
        assert time.monotonic() < deadline, f'waiting for {what}; trainer status {status}'
        time.sleep(0.2)


@pytest.mark.timeout(600)
def test_an_arena_spread_over_two_hosts_plays_over_lossy_slow_links(ros_domain, tmp_path):
    # Online training over these links is not covered: it crawled on the model updates (2
    # updates in 120 s, with the profile below); see README, "Arenas on other machines".
    checkpoint = initial_checkpoint(parse_launch(['train', '--run-dir', str(tmp_path / 'run')]))
    arguments = parse_launch(['execute', '--checkpoint', str(checkpoint), '--copies', '2', '--episodes', '8'])
    commands = profile_commands(arguments)
    environment = {
        **os.environ,
        'ROS_DOMAIN_ID': str(ros_domain),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
        'FASTDDS_DEFAULT_PROFILES_FILE': str(LOSSY_LINKS_PROFILE),
    }
    with (
        VirtualHosts(2, Impairment(loss=0.05, delay_s=0.020)) as hosts,
        ProcessGroup(log_dir=tmp_path / 'logs', env=environment, grace_s=10.0) as group,
    ):
        group.start('agent0', hosts.command(1, commands['agent0']))
        group.start('env0', hosts.command(0, commands['env0']))
        codes = group.wait(['env0'], timeout_s=500)  # a fault path: the env ends on its episodes
        env = summary_line(group.processes['env0'].output(), 'LIOM_ENV')
        group.stop()
    assert codes['env0'] == 0, group.processes['env0'].output()[-3000:]
    assert env is not None
    assert env['episodes'] >= 8
    # A loss repaired only after the 5 s fault path (a lost repair too) is a timeout: counted,
    # and the run goes on from the next tick.
    assert env['timeouts'] < env['ticks'] / 10
    assert env['round_trip_ms_p50'] >= 40  # the answers did cross the slow links (2 x 20 ms)
    link = json.loads(hosts.link_report.removeprefix('LIOM_LINK '))
    assert link['dropped'] > 0, link


@pytest.mark.timeout(900)
def test_a_partitioned_arena_host_rejoins_and_the_other_keeps_training(ros_domain, tmp_path):
    with (
        VirtualHosts(3) as hosts,
        _training(hosts, ros_domain, tmp_path, '10M', copies=2) as group,
    ):
        _wait_for(
            group,
            lambda s: min(_received(s, '/arena_0'), _received(s, '/arena_1')) >= 50,
            'both arenas trained from',
        )
        hosts.partition(2)  # arena 1's host
        cut = time.monotonic()
        time.sleep(1.0)  # the statuses lag by up to 0.5 s
        during = _trainer_status(group)
        _wait_for(
            group,
            lambda s: _received(s, '/arena_0') >= _received(during, '/arena_0') + 50,
            'arena 0 trained from while arena 1 is cut off',
        )
        time.sleep(max(0.0, 10.0 - (time.monotonic() - cut)))  # the partition lasts 10 s
        before_heal = _trainer_status(group)
        hosts.heal(2)
        _wait_for(
            group,
            lambda s: _received(s, '/arena_1') >= _received(before_heal, '/arena_1') + 50,
            'arena 1 trained from again after the heal',
        )
        codes = group.stop()
        summary = summary_line(group.processes['trainer'].output(), 'LIOM_TRAINER')
    assert _received(before_heal, '/arena_1') == _received(during, '/arena_1')  # nothing got through
    assert codes['trainer'] == 0
    assert summary is not None
    assert summary['steps'] > 0
