"""`liom launch` supervising its nodes: a crashed node restarted when asked, else an error exit."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from liom_msgs.msg import AgentObservation
from liom_msgs_py import topics
from liom_trainer.launch import initial_checkpoint, parse_launch

pytestmark = pytest.mark.ros

ARENA = '/arena_0'


def _pid_of(marker: str, executable: str) -> int | None:
    """The pid of the node whose command line holds ``marker`` (a path unique to the test)."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if marker in command and f' {executable} ' in command:
            return int(entry.name)
    return None


def _stop(launch: subprocess.Popen[str]) -> None:
    """Stop a launch still running as Ctrl-C would (it stops its nodes), then for good."""
    if launch.poll() is None:
        launch.send_signal(signal.SIGINT)
        try:
            launch.wait(timeout=60)
        except subprocess.TimeoutExpired:
            launch.kill()


def _launch(argv: list[str], log_dir: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, '-m', 'liom_trainer.cli', 'launch', *argv, '--log-dir', str(log_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _kill_mid_run(
    launch: subprocess.Popen[str],
    probe,
    ticks,
    after_ticks: int,
    marker: str,
    executable: str,
    timeout_s: float,
) -> tuple[str, str]:
    """Once ``after_ticks`` ticks went out, SIGKILL the node; the launch's output when it ends."""
    try:
        probe.spin_until(lambda: len(ticks) >= after_ticks, 120, f'{after_ticks} ticks')
        pid = _pid_of(marker, executable)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        return launch.communicate(timeout=timeout_s)
    finally:
        _stop(launch)


@pytest.fixture
def ticks(probe):
    """Ticks of /arena_0 the probe has received (subscribed for one test)."""
    received: list[AgentObservation] = []
    subscription = probe.node.create_subscription(
        AgentObservation, f'{ARENA}/{topics.AGENT_OBSERVATION}', received.append, topics.stream_qos()
    )
    yield received
    probe.node.destroy_subscription(subscription)


def test_a_killed_trainer_ends_the_launch_with_an_error_naming_it(ros_domain, probe, ticks, tmp_path):
    run_dir = tmp_path / 'run'
    launch = _launch(
        ['train', '--copies', '2', '--steps', '10M', '--run-dir', str(run_dir)], tmp_path / 'logs'
    )
    out, err = _kill_mid_run(launch, probe, ticks, 20, str(run_dir), 'trainer_node', timeout_s=120)
    assert launch.returncode == 1, out + err
    assert (
        'liom launch: error: trainer was killed by SIGKILL (pass --respawn N to restart crashed nodes)' in err
    )
    assert 'trainer: exit -9, no summary' in out


def test_a_running_profile_prints_a_status_line_per_node(ros_domain, tmp_path):
    checkpoint = initial_checkpoint(parse_launch(['train', '--run-dir', str(tmp_path / 'initial')]))
    argv = ['record', '--checkpoint', str(checkpoint), '--episodes', '0', '--bag-dir', str(tmp_path / 'bags')]
    launch = _launch([*argv, '--status-every', '0.5'], tmp_path / 'logs')
    assert launch.stdout is not None
    seen: dict[str, str] = {}
    try:
        # Until each node has reported progress (the statuses come every 0.5 s however slow the
        # nodes are; 300 s is a fault path only).
        deadline = time.monotonic() + 300
        while not {'env0', 'agent0', 'recorder'} <= {n for n, text in seen.items() if _progressed(text)}:
            assert time.monotonic() < deadline, seen
            line = launch.stdout.readline()
            assert line, 'the launch ended early'
            match = re.fullmatch(r'liom launch \[\d+ s\] (\w+): (.*)\n', line)
            if match:
                seen[match[1]] = match[2]
    finally:
        _stop(launch)
    assert re.fullmatch(r'[\d,]+ episodes \(mean return -?[\d.]+\), [\d,]+ ticks, 0 timeouts', seen['env0'])
    assert re.fullmatch(r'[\d,]+ ticks answered, model version \d+', seen['agent0'])
    assert re.fullmatch(r'[\d,]+ messages in .*', seen['recorder'])
    assert launch.returncode == 0


def _progressed(status: str) -> bool:
    """Whether a status line shows a node that has done something (a count above 0 first)."""
    first = status.split(' ', 1)[0].replace(',', '')
    return first.isdigit() and int(first) > 0
