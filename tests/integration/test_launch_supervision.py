"""`liom launch` supervising its nodes: a crashed node restarted when asked, else an error exit."""

from __future__ import annotations

import json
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


def test_a_killed_agent_is_restarted_when_asked_and_the_episodes_complete(ros_domain, probe, ticks, tmp_path):
    checkpoint = initial_checkpoint(parse_launch(['train', '--run-dir', str(tmp_path / 'initial')]))
    argv = ['execute', '--checkpoint', str(checkpoint), '--copies', '2', '--episodes', '400']
    launch = _launch([*argv, '--respawn', '2', '--respawn-delay', '0.5'], tmp_path / 'logs')
    out, err = _kill_mid_run(launch, probe, ticks, 100, str(checkpoint), 'agent_node', timeout_s=300)
    assert launch.returncode == 0, out + err
    assert f"in ROS domain {ros_domain} (the shell's ROS_DOMAIN_ID; logs in" in out
    assert 'liom launch: agent0 was killed by SIGKILL; restarting it in 0.5 s (restart 1 of 2)' in out
    assert 'agent0: exit 0 after 1 restart(s), {' in out
    env = next(line for line in out.splitlines() if line.startswith('env0: exit 0, '))
    assert '"episodes": 400' in env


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


def _child_of(launch: subprocess.Popen[str], executable: str) -> int:
    """The pid of the launch's node process running ``executable``."""
    children = Path(f'/proc/{launch.pid}/task/{launch.pid}/children').read_text().split()
    for child in children:
        command = Path(f'/proc/{child}/cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        if f' {executable} ' in command:
            return int(child)
    msg = f'no {executable} among the launch processes {children}'
    raise AssertionError(msg)


def test_a_killed_env_is_restarted_and_training_goes_on_to_its_steps(ros_domain, probe, ticks, tmp_path):
    run_dir = tmp_path / 'run'
    launch = _launch(
        ['train', '--copies', '2', '--steps', '3000', '--run-dir', str(run_dir), '--respawn', '1'],
        tmp_path / 'logs',
    )
    try:
        probe.spin_until(lambda: len(ticks) >= 100, 120, '100 ticks')
        os.kill(_child_of(launch, 'env_node'), signal.SIGKILL)
        out, err = launch.communicate(timeout=240)  # a fault path: the run ends on its steps
    finally:
        _stop(launch)
    assert launch.returncode == 0, out + err
    assert 'liom launch: env0 was killed by SIGKILL; restarting it' in out
    trainer = json.loads(next(line for line in out.splitlines() if line.startswith('trainer: exit 0, '))[17:])
    assert trainer['steps'] >= 3000
    assert trainer['env_restarts'] == {ARENA: 1}
    agent = json.loads(next(line for line in out.splitlines() if line.startswith('agent0: exit 0, '))[16:])
    assert agent['env_restarts'] == 1
