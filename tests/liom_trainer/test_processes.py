import signal
import sys
import textwrap
import time
from pathlib import Path

import pytest

from liom_trainer.processes import NodeProcess, ProcessGroup, node_command, ros_arguments, summary_line

GRACE_S = 5.0
"""How long a signalled process has to exit before the next signal: on a loaded machine 0.5 s was
not enough for Python to take and handle SIGINT (the run escalated to SIGTERM). A process that
exits ends the wait at once; only the escalation cases wait it out."""

IGNORES = {
    'nothing': '',
    'SIGINT': 'signal.signal(signal.SIGINT, signal.SIG_IGN)',
    'SIGINT and SIGTERM': (
        'signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN)'
    ),
}


def _sleeper(ignore: str) -> list[str]:
    code = textwrap.dedent(f"""
        import signal, sys, time
        {ignore}
        print('ready', flush=True)
        time.sleep(600)
    """)
    return [sys.executable, '-c', code]


def _gone(pid: int) -> bool:
    # A killed orphan is a zombie until init reaps it, which a container's init may do late or
    # never: a zombie no longer runs, so it counts as gone. The deadline only guards against a
    # hang (a process that was not killed); on a loaded machine the kill itself can take seconds.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ('Z', 'X'):
            return True
        time.sleep(0.01)
    return False


def _wait_ready(process) -> None:
    deadline = time.monotonic() + 120  # a fault guard: the wait ends with the 'ready' line
    while 'ready' not in process.output():
        assert time.monotonic() < deadline, process.output()
        time.sleep(0.01)


@pytest.mark.parametrize(
    ('ignored', 'expected'),
    [
        ('nothing', -signal.SIGINT),
        ('SIGINT', -signal.SIGTERM),
        ('SIGINT and SIGTERM', -signal.SIGKILL),
    ],
)
def test_stop_escalates_until_the_process_exits(tmp_path, ignored, expected):
    with ProcessGroup(log_dir=tmp_path, grace_s=GRACE_S) as group:
        process = group.start('sleeper', _sleeper(IGNORES[ignored]))
        _wait_ready(process)
        codes = group.stop()
    assert codes == {'sleeper': expected}


def _stopping(marker: Path, waits_for_marker: bool) -> list[str]:
    """A process that on SIGINT writes ``marker``, or waits (2 s at most) to see it written."""
    if waits_for_marker:
        body = f"""
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline and not os.path.exists({str(marker)!r}):
                time.sleep(0.01)
            print('saw the next stage stop:', os.path.exists({str(marker)!r}), flush=True)"""
    else:
        body = f"""
            open({str(marker)!r}, 'w').close()"""
    code = f"""
        import os, signal, sys, time
        def on_signal(signum, frame):{body}
            sys.exit(0)
        signal.signal(signal.SIGINT, on_signal)
        print('ready', flush=True)
        time.sleep(600)
    """
    return [sys.executable, '-c', textwrap.dedent(code)]


def test_a_stage_is_stopped_only_once_the_one_before_has_exited(tmp_path):
    # Stopped together, the later process would write its marker within the earlier one's wait.
    marker = tmp_path / 'later-stopped'
    with ProcessGroup(log_dir=tmp_path, grace_s=GRACE_S) as group:
        earlier = group.start('earlier', _stopping(marker, waits_for_marker=True))
        later = group.start('later', _stopping(marker, waits_for_marker=False))
        for process in (earlier, later):
            _wait_ready(process)
        codes = group.stop_in_stages([['earlier'], ['later']])
    assert codes == {'earlier': 0, 'later': 0}
    assert 'saw the next stage stop: False' in earlier.output()
    assert marker.exists()


def _fail_inside_staged_group(tmp_path, marker: Path, started: dict[str, NodeProcess]) -> None:
    stages = [['earlier'], ['later']]  # 'unstaged' is in none
    with ProcessGroup(log_dir=tmp_path, grace_s=GRACE_S, stop_stages=lambda names: stages) as group:
        started['earlier'] = group.start('earlier', _stopping(marker, waits_for_marker=True))
        started['later'] = group.start('later', _stopping(marker, waits_for_marker=False))
        started['unstaged'] = group.start('unstaged', _sleeper(''))
        for process in started.values():
            _wait_ready(process)
        raise RuntimeError('test failure')


def test_leaving_the_block_on_error_stops_in_the_groups_stages_and_spares_none(tmp_path):
    started: dict[str, NodeProcess] = {}
    with pytest.raises(RuntimeError, match='test failure'):
        _fail_inside_staged_group(tmp_path, tmp_path / 'later-stopped', started)
    assert 'saw the next stage stop: False' in started['earlier'].output()
    assert {name: p.returncode() for name, p in started.items()} == {
        'earlier': 0,
        'later': 0,
        'unstaged': -signal.SIGINT,
    }


def _fail_inside_group(tmp_path, started: list[NodeProcess]) -> None:
    with ProcessGroup(log_dir=tmp_path, grace_s=GRACE_S) as group:
        started.append(group.start('a', _sleeper('')))
        started.append(group.start('b', _sleeper(IGNORES['SIGINT and SIGTERM'])))
        for process in started:
            _wait_ready(process)
        raise RuntimeError('test failure')


def test_leaving_the_block_on_error_stops_everything(tmp_path):
    started: list[NodeProcess] = []
    with pytest.raises(RuntimeError, match='test failure'):
        _fail_inside_group(tmp_path, started)
    assert [p.returncode() for p in started] == [-signal.SIGINT, -signal.SIGKILL]


def test_children_of_a_process_do_not_outlive_the_group(tmp_path):
    code = textwrap.dedent("""
        import subprocess, sys, time
        child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'])
        print('ready', child.pid, flush=True)
        time.sleep(600)
    """)
    with ProcessGroup(log_dir=tmp_path, grace_s=GRACE_S) as group:
        parent = group.start('parent', [sys.executable, '-c', code])
        _wait_ready(parent)
        child_pid = int(parent.output().split()[1])
    assert _gone(child_pid)


def test_duplicate_names_are_refused(tmp_path):
    with ProcessGroup(log_dir=tmp_path) as group:
        group.start('x', [sys.executable, '-c', 'pass'])
        with pytest.raises(ValueError, match="process name 'x' is already used"):
            group.start('x', [sys.executable, '-c', 'pass'])


def test_node_command_goes_through_liom_run():
    argv = node_command('liom_env_node', 'env_node', ['-p', 'copies:=2'])
    assert argv == [
        sys.executable,
        '-m',
        'liom_trainer.run',
        'liom_env_node',
        'env_node',
        '--ros-args',
        '-p',
        'copies:=2',
    ]


def test_ros_arguments_write_each_value_as_the_parameter_literal_of_its_type(tmp_path):
    args = ros_arguments(
        '/arena_1',
        {'copies': 2, 'publish_privileged': False, 'arenas': ['/arena_0', '/arena_1'], 'ids': [0, 3]},
    )
    assert args == [
        '-r',
        '__ns:=/arena_1',
        '-p',
        'copies:=2',
        '-p',
        'publish_privileged:=false',
        '-p',
        "arenas:=['/arena_0', '/arena_1']",
        '-p',
        'ids:=[0, 3]',
    ]
    assert ros_arguments(None, {'bag_dir': tmp_path}) == ['-p', f'bag_dir:={tmp_path}']
    assert ros_arguments() == []


def test_a_summary_line_is_the_last_one_with_its_tag_and_strict_json():
    output = 'LIOM_ENV {"ticks": 1}\nnoise\nLIOM_ENV {"ticks": 2, "p50": null}\n'
    assert summary_line(output, 'LIOM_ENV') == {'ticks': 2, 'p50': None}
    assert summary_line(output, 'LIOM_AGENT') is None
    with pytest.raises(ValueError, match='NaN in a summary line is not JSON'):
        summary_line('LIOM_ENV {"p50": NaN}', 'LIOM_ENV')


def test_a_graph_runs_in_the_domain_asked_for_then_the_shells_then_a_free_reserved_one(monkeypatch):
    from liom_trainer.processes import ros_domain

    monkeypatch.setenv('ROS_DOMAIN_ID', '42')
    with ros_domain(7) as (domain, chosen):
        assert (domain, chosen) == (7, 'as asked (--domain)')
    with ros_domain() as (domain, chosen):
        assert (domain, chosen) == (42, "the shell's ROS_DOMAIN_ID")
    monkeypatch.delenv('ROS_DOMAIN_ID')
    with ros_domain() as (first, chosen), ros_domain() as (second, _):
        assert chosen.startswith('a free one, reserved for this run')
        assert first != second  # two runs on one host never share one


@pytest.mark.parametrize(('requested', 'shell'), [(233, None), (-1, None), (None, 'seven'), (None, '300')])
def test_a_domain_id_out_of_range_is_refused(monkeypatch, requested, shell):
    from liom_trainer.processes import ros_domain

    if shell is None:
        monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    else:
        monkeypatch.setenv('ROS_DOMAIN_ID', shell)
    with (
        pytest.raises(ValueError, match=r'a ROS domain id is an integer in \[0, 232\]'),
        ros_domain(requested),
    ):
        pass
