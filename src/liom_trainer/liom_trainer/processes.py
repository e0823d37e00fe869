"""Start, supervise and tear down groups of node processes (ROS-free).

The launch profiles, the main job, the benchmark and the test harness all start nodes through
:class:`ProcessGroup`, so every one of them tears its processes down the same way: SIGINT, then
SIGTERM, then SIGKILL to each process group, each after a grace period.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = [
    'MAX_DOMAIN_ID',
    'NodeProcess',
    'ProcessGroup',
    'node_command',
    'ros_arguments',
    'ros_domain',
    'summary_line',
]


MAX_DOMAIN_ID = 232
"""The largest ROS 2 domain id (the DDS port mapping leaves 0-232 usable on Linux)."""


@contextlib.contextmanager
def ros_domain(requested: int | None = None) -> Iterator[tuple[int, str]]:
    """The ROS domain a graph of nodes runs in, and where that choice came from.

    ``requested`` wins; then the shell's ``ROS_DOMAIN_ID``; else a domain no other graph on this
    host uses, reserved (through ROS 2's ``domain_coordinator``) for as long as the block runs, so
    that two runs or two users on one host never exchange messages.

    Raises:
        ValueError: ``requested`` or ``ROS_DOMAIN_ID`` is not an integer in [0, 232].
    """
    if requested is not None:
        yield _domain(requested, '--domain'), 'as asked (--domain)'
        return
    shell = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if shell:
        try:
            value = int(shell)
        except ValueError:
            value = -1
        yield _domain(value, f'ROS_DOMAIN_ID={shell!r}'), "the shell's ROS_DOMAIN_ID"
        return
    from domain_coordinator import domain_id

    with domain_id() as free:
        yield int(free), 'a free one, reserved for this run (set ROS_DOMAIN_ID or --domain to choose)'


def _domain(value: int, what: str) -> int:
    if not 0 <= value <= MAX_DOMAIN_ID:
        msg = f'{what}: a ROS domain id is an integer in [0, {MAX_DOMAIN_ID}]'
        raise ValueError(msg)
    return value


def node_command(package: str, executable: str, ros_args: Sequence[str] = ()) -> list[str]:
    """Return the argv that runs ``executable`` of ``package`` like ``ros2 run`` would.

    The command goes through ``liom-run`` in the current interpreter, so it works from the pip
    install, where there is no ``ros2`` command line.

    Args:
        package: ROS package name, e.g. ``liom_env_node``.
        executable: Console-script name declared by that package.
        ros_args: Arguments after ``--ros-args``, e.g. ``['-p', 'copies:=2']``.

    """
    argv = [sys.executable, '-m', 'liom_trainer.run', package, executable]
    if ros_args:
        argv += ['--ros-args', *ros_args]
    return argv


def ros_arguments(namespace: str | None = None, parameters: Mapping[str, object] | None = None) -> list[str]:
    """Return the ``--ros-args`` part that puts a node in ``namespace`` with ``parameters``.

    Values are written as ROS parameter literals: booleans as ``true``/``false``, lists as
    ``[a, b]`` with strings quoted, so the node declares them with the intended type.

    Args:
        namespace: Absolute namespace such as ``/arena_0``; ``None`` keeps the node's own.
        parameters: Parameter name -> value.

    """
    args = [] if namespace is None else ['-r', f'__ns:={namespace}']
    for name, value in (parameters or {}).items():
        args += ['-p', f'{name}:={_parameter_literal(value)}']
    return args


def _parameter_literal(value: object) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(repr(v) if isinstance(v, str) else _parameter_literal(v) for v in value) + ']'
    return str(value)


@dataclass
class NodeProcess:
    """One supervised process: its name, command, log file and ``Popen`` handle."""

    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes]
    env: Mapping[str, str] | None = None
    """Extra environment variables it was started with (a restart gets them again)."""

    def returncode(self) -> int | None:
        """Return the exit code, or ``None`` while the process runs."""
        return self.popen.poll()

    def output(self) -> str:
        """Return everything the process wrote to stdout and stderr so far."""
        return self.log_path.read_text(errors='replace') if self.log_path.exists() else ''


@dataclass
class ProcessGroup:
    """Processes started together and stopped together, also when the caller fails.

    Use as a context manager; leaving the block stops whatever still runs. Each process gets its
    own session, so a signal reaches its children too and never the supervisor's terminal.
    """

    log_dir: Path
    env: Mapping[str, str] | None = None
    grace_s: float = 5.0
    stop_stages: Callable[[list[str]], list[list[str]]] | None = None
    """Given the group's process names, the stages :meth:`stop_all` stops them in, each after
    the one before; ``None`` stops them all at once."""
    processes: dict[str, NodeProcess] = field(default_factory=dict)

    def __enter__(self) -> ProcessGroup:
        """Return the group."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Stop every process that still runs, in the group's stages."""
        self.stop_all()

    def start(self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None) -> NodeProcess:
        """Start ``argv`` as process ``name``, logging its output to ``<log_dir>/<name>.log``.

        Args:
            name: Unique name within the group.
            argv: Command to run.
            env: Extra environment variables on top of the group's environment.

        Raises:
            ValueError: ``name`` is already used in this group.

        """
        if name in self.processes:
            msg = f'process name {name!r} is already used in this group'
            raise ValueError(msg)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        return self._spawn(name, list(argv), self.log_dir / f'{name}.log', 'wb', env)

    def restart(self, name: str) -> NodeProcess:
        """Start the exited process ``name`` again with the same command, appending to its log.

        Raises:
            ValueError: ``name`` is not in this group, or it still runs.
        """
        old = self.processes.get(name)
        if old is None or old.returncode() is None:
            msg = f'process {name!r} is not an exited process of this group'
            raise ValueError(msg)
        with old.log_path.open('ab') as log:
            log.write(f'\n--- restarted after exit code {old.returncode()} ---\n'.encode())
        return self._spawn(name, old.argv, old.log_path, 'ab', old.env)

    def _spawn(
        self, name: str, argv: list[str], log_path: Path, mode: str, env: Mapping[str, str] | None
    ) -> NodeProcess:
        full_env = dict(os.environ if self.env is None else self.env)
        full_env.update(env or {})
        full_env.setdefault('PYTHONUNBUFFERED', '1')
        with log_path.open(mode) as log:
            popen = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=full_env,
                start_new_session=True,
                preexec_fn=_die_with_parent if sys.platform == 'linux' else None,
            )
        process = NodeProcess(name=name, argv=argv, log_path=log_path, popen=popen, env=env)
        self.processes[name] = process
        return process

    def running(self) -> list[str]:
        """Return the names of the processes that have not exited."""
        return [name for name, p in self.processes.items() if p.returncode() is None]

    def wait(self, names: Sequence[str] | None = None, timeout_s: float = 60.0) -> dict[str, int | None]:
        """Wait until the named processes (default: all) exit or ``timeout_s`` passes.

        Returns:
            Exit code per name; ``None`` for a process still running at the deadline.

        """
        chosen = list(self.processes) if names is None else list(names)
        deadline = time.monotonic() + timeout_s
        for name in chosen:
            remaining = max(0.0, deadline - time.monotonic())
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.processes[name].popen.wait(timeout=remaining)
        return {name: self.processes[name].returncode() for name in chosen}

    def signal(self, name: str, signum: signal.Signals) -> None:
        """Send ``signum`` to the process group of ``name`` if it still runs."""
        process = self.processes[name]
        if process.returncode() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.popen.pid, signum)

    def stop(self, names: Sequence[str] | None = None) -> dict[str, int | None]:
        """Stop the named processes (default: all): SIGINT, then SIGTERM, then SIGKILL.

        Each escalation waits ``grace_s`` for the processes to exit. Returns the exit codes.
        """
        chosen = list(self.processes) if names is None else list(names)
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [n for n in chosen if self.processes[n].returncode() is None]
            if not alive:
                break
            for name in alive:
                self.signal(name, signum)
            self.wait(alive, timeout_s=self.grace_s)
        for name in chosen:
            # A node may have left children in its session; none may outlive the group.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.processes[name].popen.pid, signal.SIGKILL)
        return {name: self.processes[name].returncode() for name in chosen}

    def stop_all(self) -> dict[str, int | None]:
        """Stop every process in the stages :attr:`stop_stages` gives; return the exit codes.

        A process no stage names is stopped last, so that none outlives the group.
        """
        if self.stop_stages is None:
            return self.stop()
        codes = self.stop_in_stages(self.stop_stages(list(self.processes)))
        codes.update(self.stop([name for name in self.processes if name not in codes]))
        return codes

    def stop_in_stages(self, stages: Sequence[Sequence[str]]) -> dict[str, int | None]:
        """Stop each stage of processes as :meth:`stop` does, the next only once it has exited.

        Returns the exit codes of all of them.
        """
        codes: dict[str, int | None] = {}
        for stage in stages:
            codes.update(self.stop(stage))
        return codes


def _die_with_parent() -> None:
    """In the child before exec: be killed when the supervisor dies, however it dies.

    Each node runs in its own session, so nothing else would stop it when a supervisor is killed
    with SIGKILL (a CI job cancelled, a test harness killed): the node would go on running in the
    ROS domain and disturb the next run. Linux's PR_SET_PDEATHSIG does it. SIGINT and SIGTERM get
    their default handling back: a supervisor started in the background by a shell ignores
    SIGINT, the child would inherit that, and the group's SIGINT would not stop it.
    """
    import ctypes

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    pr_set_pdeathsig = 1
    ctypes.CDLL('libc.so.6', use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def summary_line(output: str, tag: str) -> dict[str, Any] | None:
    """Return the JSON object of the last ``<tag> {...}`` line in a node's output, if any.

    Raises:
        ValueError: The line is not strict JSON (``NaN`` and ``Infinity`` are not JSON).
    """
    for line in reversed(output.splitlines()):
        if line.startswith(tag + ' '):
            parsed = json.loads(line[len(tag) + 1 :], parse_constant=_not_json)
            return parsed if isinstance(parsed, dict) else None
    return None


def _not_json(constant: str) -> Any:
    msg = f'{constant} in a summary line is not JSON'
    raise ValueError(msg)
