"""``liom faults``: kill -9 each node of each profile mid-run, cut and degrade the network; tabulate.

Every fault runs a real profile in a free ROS domain of its own. A node is killed through ``liom launch
--respawn 1`` once the run is under way; a network fault runs the profile's node commands on
:class:`~liom_trainer.virtual_hosts.VirtualHosts` (root only; skipped with the reason elsewhere).
Each row says whether the run recovered (reached its episodes or steps with exit 0, and every bag
opens), what the fault cost in the profile's own unit, the documented bound on that cost, and how
long the run took from the fault to make progress again.

What is lost, by fault (the bounds, in the same terms, are in README's fault table):

* a killed **env**: its episodes in progress (an env's episodes live in its memory); while
  training, also the ticks in flight, which the trainer drops (``steps_lost_at_env_restarts``);
* a killed **agent**: the episodes the env truncates when it loses its agent (one per copy);
* a killed **trainer**: the steps since its last checkpoint (every ``checkpoint_every_updates``);
* a killed **recorder**: the messages of its last flush period and of its downtime; the cut bag
  is rebuilt with :func:`~liom_trainer.bag_recovery.recover_bag`;
* a **partition** of an arena host: that arena waits (its agent is paced by the trainer), nothing
  it sends while cut off arrives, the trainer learns from the other arena meanwhile;
* **lossy, slow links**: ticks whose repair outlasts the env's ``action_timeout_s`` time out and
  truncate their episodes.

Times come from the nodes' ``LIOM_STATUS`` lines, every 0.5 s: a time to recover is accurate to
about half a second, and counts read from the last status before a kill are at most that stale.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from domain_coordinator import domain_id
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError

from liom_msgs_py import topics
from liom_msgs_py.spinning import STATUS_TAG
from liom_trainer.bag_recovery import RecoveryError, recover_bag, scan_mcap
from liom_trainer.bags import liom_typestore
from liom_trainer.config import TrainConfig
from liom_trainer.launch import (
    STOP_GRACE_S,
    initial_checkpoint,
    node_kind,
    parse_launch,
    profile_commands,
    read_summaries,
    start_order,
    stop_order,
)
from liom_trainer.link_impairment import Impairment
from liom_trainer.processes import ProcessGroup, summary_line
from liom_trainer.virtual_hosts import DDS_ENVIRONMENT, VirtualHosts, unavailable

__all__ = [
    'FAULTS',
    'LOSSY_LINKS_ENVIRONMENT',
    'LOSSY_LINKS_PROFILE',
    'Fault',
    'Outcome',
    'add_parser',
    'format_table',
    'node_statuses',
    'run_fault',
]

COPIES = 2
"""Environment copies per arena in every fault run (small: the campaign measures recovery)."""
EPISODES = 40
"""Episodes each env plays in the execute and record runs."""
TRAIN_STEPS = 8_000
"""Steps of the train runs: past the trainer's first checkpoint, so that a killed trainer resumes."""
LOSSY_TRAIN_STEPS = 500
"""Steps of the training over lossy links (2 arenas of 2 copies: 50 updates)."""
LOSSY_TRAIN_LIMIT_S = 600.0
"""Longest the training over lossy links may take before the row says it did not complete."""
CHECKPOINT_EVERY_UPDATES = 500
"""The trainer node's default ``checkpoint_every_updates``, which bounds what a killed trainer loses."""
RESTART_MARK = '--- restarted after exit code'
"""The line :meth:`ProcessGroup.restart` writes into a node's log between two incarnations."""
LOSSY_LINKS_PROFILE = Path(__file__).resolve().parent / 'config' / 'fastdds_lossy_links.xml'
"""The Fast DDS settings README recommends for lossy links (datagrams below the MTU)."""
LOSSY_LINKS_ENVIRONMENT = {
    'FASTRTPS_DEFAULT_PROFILES_FILE': str(LOSSY_LINKS_PROFILE),
    'FASTDDS_DEFAULT_PROFILES_FILE': str(LOSSY_LINKS_PROFILE),
}
"""Where Fast DDS finds that profile: 2.x (ROS 2 Jazzy's) reads the first name only, 3.x the second."""
_EXECUTABLE = {
    'env': 'env_node',
    'agent': 'agent_node',
    'trainer': 'trainer_node',
    'recorder': 'recorder_node',
}
_PROGRESS: dict[str, Callable[[dict[str, Any]], int]] = {
    'env': lambda s: int(s['ticks']),
    'agent': lambda s: int(s['ticks_answered']),
    'trainer': lambda s: int(s['steps']),
    'recorder': lambda s: sum(s['messages'].values()),
}
"""Node kind -> the count in its status that grows while it works."""
_ENV_TOPICS = (
    topics.AGENT_OBSERVATION,
    topics.OPPONENT_OBSERVATION,
    topics.OPPONENT_ACTION,
    topics.OPPONENT_EPISODE,
)


@dataclass(frozen=True)
class Fault:
    """One fault of the campaign: what is done to which part of which profile."""

    profile: str
    """``execute``, ``train`` or ``record`` (``liom launch`` profiles), on virtual hosts for the network."""
    target: str
    """The node killed (``env0``, ``agent0``, ``trainer``, ``recorder``) or ``network``."""
    action: str
    """What is done: ``kill -9``, ``partition 10 s``, ``5% loss, 20 ms``."""

    @property
    def name(self) -> str:
        """The fault as the table and ``--only`` name it: ``train/trainer``, ``train/partition``."""
        return f'{self.profile}/{self.target if self.target != "network" else self.action.split()[0]}'


@dataclass(frozen=True)
class Outcome:
    """What one fault did to its run."""

    fault: Fault
    recovered: bool
    """The run reached its episodes or steps, every process ended with exit 0, every bag opens."""
    lost: int
    """What the fault cost, in ``unit``."""
    bound: int
    """The most it may cost (documented per fault kind)."""
    unit: str
    recover_s: float | None
    """From the fault (a heal, for a partition) to the first progress after it; ``None``: never."""
    unreadable_bags: int = 0
    detail: str = ''
    """Why the run did not recover, or what else was seen."""
    figures: Mapping[str, float] = field(default_factory=dict)
    """Other measurements of the run, by name (``answers_while_cut``, ``round_trip_ms_p50``, ...)."""


FAULTS = (
    Fault('execute', 'env0', 'kill -9'),
    Fault('execute', 'agent0', 'kill -9'),
    Fault('train', 'env0', 'kill -9'),
    Fault('train', 'agent0', 'kill -9'),
    Fault('train', 'trainer', 'kill -9'),
    Fault('record', 'env0', 'kill -9'),
    Fault('record', 'agent0', 'kill -9'),
    Fault('record', 'recorder', 'kill -9'),
    Fault('train', 'network', 'partition 10 s'),
    Fault('execute', 'network', 'lossy 5% loss, 20 ms'),
    Fault('train', 'network', 'lossy 5% loss, 20 ms'),
)
"""The campaign, in the order it runs."""


def node_statuses(log: Path) -> list[dict[str, Any] | None]:
    """The last ``LIOM_STATUS`` of each incarnation of a node, from its launch log (oldest first)."""
    text = log.read_text(errors='replace') if log.exists() else ''
    text = text[: text.rfind('\n') + 1]  # only whole lines: the node may be writing its next one
    return [summary_line(part, STATUS_TAG) for part in text.split(RESTART_MARK)]


def _progress(kind: str, status: dict[str, Any] | None) -> int:
    return 0 if status is None else _PROGRESS[kind](status)


def _child_running(parent: int, executable: str) -> int | None:
    """The pid of ``parent``'s child process that runs ``executable`` (a node of a launch)."""
    try:
        children = Path(f'/proc/{parent}/task/{parent}/children').read_text().split()
    except OSError:
        return None
    for child in children:
        try:
            command = Path(f'/proc/{child}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if executable.encode() in command:
            return int(child)
    return None


def _wait(
    condition: Callable[[], bool], what: str, failure: Callable[[], str | None], limit_s: float
) -> None:
    """Until ``condition`` holds, or ``failure`` names why it never will; ``limit_s`` is a fault path."""
    deadline = time.monotonic() + limit_s
    while not condition():
        problem = failure()
        if problem is not None:
            msg = f'{problem} while waiting for {what}'
            raise RuntimeError(msg)
        if time.monotonic() > deadline:
            msg = f'no {what} within {limit_s:.0f} s'
            raise RuntimeError(msg)
        time.sleep(0.1)


def _launch_ended(launch: subprocess.Popen[bytes]) -> Callable[[], str | None]:
    return lambda: None if launch.poll() is None else f'the launch ended (exit {launch.returncode})'


def _launch_argv(fault: Fault, work: Path, env: str, domain: int) -> list[str]:
    run_dir = work / 'run'
    common = [
        '--env',
        env,
        '--domain',
        str(domain),
        '--copies',
        str(COPIES),
        '--respawn',
        '1',
        '--respawn-delay',
        '0.5',
    ]
    common += ['--status-every', '0.5', '--log-dir', str(work / 'logs')]
    if fault.profile == 'train':
        return ['train', *common, '--steps', str(TRAIN_STEPS), '--run-dir', str(run_dir)]
    checkpoint = initial_checkpoint(parse_launch(['train', '--env', env, '--run-dir', str(run_dir)]))
    argv = [fault.profile, *common, '--checkpoint', str(checkpoint), '--episodes', str(EPISODES)]
    return argv + (['--bag-dir', str(work / 'bags')] if fault.profile == 'record' else [])


def _kill_fault(fault: Fault, work: Path, env: str, domain: int) -> Outcome:
    """Kill ``fault.target`` mid-run under ``liom launch --respawn 1``; what it cost."""
    kind = node_kind(fault.target)
    output = work / 'launch.out'
    with output.open('wb') as out:
        launch = subprocess.Popen(
            [sys.executable, '-m', 'liom_trainer.cli', 'launch', *_launch_argv(fault, work, env, domain)],
            stdout=out,
            stderr=subprocess.STDOUT,
            # Kills are faults of processes, not of the network: keep the graph on this machine.
            env={**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},
        )
    try:
        logs = work / 'logs'

        def status(name: str) -> list[dict[str, Any] | None]:
            found = sorted(logs.glob(f'*/{name}.log'))
            return node_statuses(found[0]) if found else [None]

        # Under way: training past the trainer's first checkpoint, else 100 ticks.
        watched, enough = ('trainer', 6_000) if fault.profile == 'train' else ('env0', 100)
        if fault.profile == 'train' and fault.target != 'trainer':
            enough = 1_000
        _wait(
            lambda: _progress(node_kind(watched), status(watched)[-1]) >= enough,
            f'{enough} {watched} progress',
            _launch_ended(launch),
            600,
        )
        if kind == 'recorder':  # a kill that leaves a chunk to recover, not only the topics' history
            _wait(
                lambda: _flushed_messages(work / 'bags') > 0,
                'a flushed chunk in the bag',
                _launch_ended(launch),
                600,
            )
        at_kill = _progress(kind, status(fault.target)[-1])
        trainer_at_kill = _progress('trainer', status('trainer')[-1]) if fault.profile == 'train' else 0
        pid = _child_running(launch.pid, _EXECUTABLE[kind])
        if pid is None:
            return Outcome(fault, False, 0, 0, '', None, detail=f'no {fault.target} process to kill')
        os.kill(pid, signal.SIGKILL)
        killed = time.monotonic()

        def back() -> bool:
            incarnations = status(fault.target)
            if len(incarnations) < 2:
                return False
            # A resumed trainer must get past where it was; a new env, agent or recorder starts at 0.
            floor = at_kill if kind == 'trainer' else 0
            return _progress(kind, incarnations[-1]) > floor

        recover_s: float | None = None
        not_back = ''
        try:
            _wait(back, f'progress of the restarted {fault.target}', _launch_ended(launch), 600)
            recover_s = time.monotonic() - killed
        except RuntimeError as error:
            not_back = str(error)
        code = launch.wait(timeout=900)  # a fault path: the run ends on its episodes or steps
    finally:
        if launch.poll() is None:
            launch.send_signal(signal.SIGINT)
            launch.wait(timeout=120)
    text = output.read_text(errors='replace')
    summaries = read_summaries(text)
    lost, bound, unit, unreadable, detail = _cost(fault, summaries, work, logs, trainer_at_kill, recover_s)
    finished = _finished(fault, summaries)
    recovered = code == 0 and recover_s is not None and finished and unreadable == 0
    if not recovered:
        detail = _failure(fault, code, not_back, finished, detail, text)
    agent = summaries.get('agent0', {}).get('summary', {})
    figures = {'agent_saw_env_restarts': float(agent.get('env_restarts', 0))}
    trainer = summaries.get('trainer', {}).get('summary', {})
    if trainer:
        figures['trainer_saw_env_restarts'] = float(trainer.get('env_restarts', {}).get('/arena_0', 0))
        figures['agent_released_by_new_trainer'] = float(agent.get('released_by_new_trainer', 0))
    return Outcome(fault, recovered, lost, bound, unit, recover_s, unreadable, detail, figures)


def _failure(fault: Fault, code: int, not_back: str, finished: bool, detail: str, output: str) -> str:
    """Each condition of a kill's recovery that failed, then ``detail`` or the launch's last line.

    A rare failure must be readable from the report alone.
    """
    failed = [f'launch exit {code}'] if code != 0 else []
    if not_back:
        failed.append(not_back)
    if not finished:
        failed.append(f'the run ended short of its {"steps" if fault.profile == "train" else "episodes"}')
    last = (output.strip().splitlines() or ['(no output)'])[-1]
    return '; '.join([*failed, detail or f'last launch line: {last}'])


def _flushed_messages(bag_dir: Path) -> int:
    """Messages in the complete chunks of the bags being written in ``bag_dir``."""
    total = 0
    for bag in bag_dir.glob('*/*.mcap'):
        try:
            total += len(scan_mcap(bag.parent).messages)
        except RecoveryError:  # not started yet
            continue
    return total


def _finished(fault: Fault, summaries: dict[str, dict[str, Any]]) -> bool:
    if fault.profile == 'train':
        trainer = summaries.get('trainer', {}).get('summary', {})
        return int(trainer.get('steps', 0)) >= TRAIN_STEPS
    env = summaries.get('env0', {}).get('summary', {})
    return int(env.get('episodes', 0)) >= EPISODES


def _cost(
    fault: Fault,
    summaries: dict[str, dict[str, Any]],
    work: Path,
    logs: Path,
    trainer_at_kill: int,
    recover_s: float | None,
) -> tuple[int, int, str, int, str]:
    """What the fault cost: (lost, bound, unit, unreadable bags, detail)."""

    def summary(name: str) -> dict[str, Any]:
        return dict(summaries.get(name, {}).get('summary', {}))

    unreadable, recorded, detail = _bags(work / 'bags') if fault.profile == 'record' else (0, {}, '')
    kind = node_kind(fault.target)
    if fault.profile == 'record':
        # Everything the surviving publisher sent should be in the bags.
        if kind == 'env':
            sent = {f'/arena_0/{topics.AGENT_ACTION}': int(summary('agent0').get('ticks_answered', 0))}
        else:
            published = summary('env0').get('published', {})
            sent = {f'/arena_0/{t}': int(published.get(t, 0)) for t in _ENV_TOPICS}
        lost = sum(max(0, n - recorded.get(topic, 0)) for topic, n in sent.items())
        bound = 0
        if kind == 'recorder':
            # The last flush period and the downtime, at the run's message rate.
            elapsed = max(1e-9, float(summary('env0').get('ticks', 1)) / _tick_rate(summary('env0')))
            bound = int(sum(sent.values()) * (1.0 + (recover_s or 0.0)) / elapsed) + 1
        return lost, bound, 'messages', unreadable, detail
    if kind == 'env':
        agent = summary('agent0')
        lost = int(agent.get('env_restarts', 0)) * COPIES
        bound, unit = COPIES, 'episodes'
        if fault.profile == 'train':
            dropped = summary('trainer').get('steps_lost_at_env_restarts', {}).get('/arena_0', 0)
            rollout = TrainConfig().rollout_length
            return lost + int(dropped), COPIES + COPIES * rollout, 'episodes + steps', 0, ''
        return lost, bound, unit, 0, ''
    if kind == 'agent':
        env = summary('env0')
        lost = (int(env.get('timeouts', 0)) + int(env.get('agents_lost', 0))) * COPIES
        return lost, COPIES, 'episodes', 0, ''
    # The trainer: from the step it had reached to the step it resumed at.
    resumed = _resumed_step(logs)
    lost = max(0, trainer_at_kill - resumed) if resumed is not None else trainer_at_kill
    bound = CHECKPOINT_EVERY_UPDATES * TrainConfig().rollout_length * COPIES
    note = '' if resumed is not None else 'no resume line in the trainer log'
    return lost, bound, 'steps', 0, note


def _tick_rate(env: dict[str, Any]) -> float:
    """Ticks per second of an env from its summary (``steps_per_second`` counts every copy)."""
    rate = env.get('steps_per_second') or 0.0
    return max(1e-9, float(rate) / COPIES)


def _resumed_step(logs: Path) -> int | None:
    for log in logs.glob('*/trainer.log'):
        for line in log.read_text(errors='replace').splitlines():
            if 'resuming ' in line and ', step ' in line:
                return int(line.rsplit(', step ', 1)[1].split()[0])
    return None


def _bags(bag_dir: Path) -> tuple[int, dict[str, int], str]:
    """(unreadable bags, distinct messages per topic over all bags, detail); cut bags recovered first.

    A restarted recorder is sent the publishers' history (transient-local), which may hold
    messages the killed one had written already: a message is counted once, by its topic and
    bytes (every message differs in its step keys or stamp).
    """
    unreadable, seen, notes = 0, set[tuple[str, bytes]](), []
    duplicates = 0
    for bag in sorted(p for p in bag_dir.iterdir() if p.is_dir()) if bag_dir.is_dir() else []:
        if bag.name.endswith('-recovered'):
            continue
        if not (bag / 'metadata.yaml').exists():
            try:
                bag, scan = recover_bag(bag)
            except RecoveryError as error:
                unreadable += 1
                notes.append(str(error))
                continue
            notes.append(f'{bag.name}: {len(scan.messages)} messages recovered')
        try:
            with AnyReader([bag], default_typestore=liom_typestore()) as reader:
                for connection, _, raw in reader.messages():
                    key = (connection.topic, hashlib.sha256(raw).digest())
                    duplicates += key in seen
                    seen.add(key)
        except (AnyReaderError, ReaderError, OSError) as error:
            unreadable += 1
            notes.append(f'{bag.name}: {error}')
    counts: dict[str, int] = {}
    for topic, _ in seen:
        counts[topic] = counts.get(topic, 0) + 1
    if duplicates:
        notes.append(f'{duplicates} messages in two bags')
    return unreadable, counts, '; '.join(notes)


@contextmanager
def _hosts_graph(
    hosts: VirtualHosts,
    domain: int,
    work: Path,
    argv: list[str],
    host_of: dict[str, int],
    extra: dict[str, str],
) -> Iterator[ProcessGroup]:
    """The profile of ``liom launch <argv>``, each node on its host, in domain ``domain``."""
    arguments = parse_launch(argv)
    arguments.status_every = 0.5
    if arguments.checkpoint is None:
        arguments.checkpoint = initial_checkpoint(arguments)
    commands = profile_commands(arguments)
    environment = {**os.environ, 'ROS_DOMAIN_ID': str(domain), **DDS_ENVIRONMENT, **extra}
    if 'FASTRTPS_DEFAULT_PROFILES_FILE' in extra:
        # The profile names its own UDP transport; Fast DDS's built-in one (the variable) would
        # take its place, with 64 KB datagrams.
        del environment['FASTDDS_BUILTIN_TRANSPORTS']
    with ProcessGroup(
        log_dir=work / 'logs', env=environment, grace_s=STOP_GRACE_S, stop_stages=stop_order
    ) as group:
        for name in start_order(commands):
            group.start(name, hosts.command(host_of[name], commands[name]))
        yield group


def _received(status: dict[str, Any] | None, arena: str) -> int:
    return 0 if status is None else int(status['received'].get(f'{arena}/{topics.AGENT_ACTION}', 0))


def _wait_in_group(
    group: ProcessGroup, name: str, condition: Callable[[dict[str, Any] | None], bool], what: str
) -> dict[str, Any] | None:
    """Node ``name``'s first status for which ``condition`` holds (600 s: a fault path only)."""
    seen: list[dict[str, Any] | None] = []

    def holds() -> bool:
        seen.append(node_statuses(group.processes[name].log_path)[-1])
        return condition(seen[-1])

    def crashed() -> str | None:
        codes = {n: p.returncode() for n, p in group.processes.items() if p.returncode() not in (None, 0)}
        return f'{codes}' if codes else None

    _wait(holds, what, crashed, 600)
    return seen[-1]


def _partition_fault(fault: Fault, work: Path, env: str, domain: int) -> Outcome:
    """Trainer on host 0, arena k on host k + 1; cut host 2 off for 10 s during training, heal."""
    argv = ['train', '--env', env, '--arenas', '2', '--copies', str(COPIES), '--steps', '10M']
    argv += ['--run-dir', str(work / 'run')]
    host_of = {'trainer': 0, 'env0': 1, 'agent0': 1, 'env1': 2, 'agent1': 2}
    with (
        VirtualHosts(3) as hosts,
        _hosts_graph(hosts, domain, work, argv, host_of, {}) as group,
    ):
        _wait_in_group(
            group,
            'trainer',
            lambda s: min(_received(s, '/arena_0'), _received(s, '/arena_1')) >= 50,
            'both arenas trained from',
        )
        hosts.partition(2)
        cut = time.monotonic()
        time.sleep(1.0)  # the statuses lag by up to 0.5 s
        during = node_statuses(group.processes['trainer'].log_path)[-1]
        _wait_in_group(
            group,
            'trainer',
            lambda s: _received(s, '/arena_0') >= _received(during, '/arena_0') + 50,
            'arena 0 trained from while arena 1 is cut off',
        )
        time.sleep(max(0.0, 10.0 - (time.monotonic() - cut)))
        before_heal = node_statuses(group.processes['trainer'].log_path)[-1]
        hosts.heal(2)
        healed = time.monotonic()
        _wait_in_group(
            group,
            'trainer',
            lambda s: _received(s, '/arena_1') > _received(before_heal, '/arena_1'),
            'arena 1 trained from after the heal',
        )
        recover_s = time.monotonic() - healed
        codes = group.stop_all()
        summary = summary_line(group.processes['trainer'].output(), 'LIOM_TRAINER') or {}
    through = _received(before_heal, '/arena_1') - _received(during, '/arena_1')
    dropped = sum(int(n) for n in summary.get('dropped', {}).values())
    recovered = codes.get('trainer') == 0 and int(summary.get('steps', 0)) > 0
    detail = f'{through} answers of arena 1 arrived while it was cut off'
    figures = {'answers_while_cut': float(through), 'trainer_steps': float(summary.get('steps', 0))}
    return Outcome(
        fault, recovered, dropped, 0, 'messages dropped', recover_s, detail=detail, figures=figures
    )


def _impairment(fault: Fault) -> Impairment:
    """The link impairment a fault's action names: ``lossy 5% loss, 20 ms``."""
    match = re.fullmatch(r'lossy (\d+(?:\.\d+)?)% loss, (\d+) ms', fault.action)
    if match is None:
        msg = f'{fault.action!r} names no impairment (expected "lossy P% loss, D ms")'
        raise ValueError(msg)
    return Impairment(loss=float(match[1]) / 100, delay_s=float(match[2]) / 1000)


def _lossy_fault(fault: Fault, work: Path, env: str, domain: int) -> Outcome:
    """An env and its agent on two hosts whose links lose 5% of the frames and add 20 ms each way."""
    checkpoint = initial_checkpoint(parse_launch(['train', '--env', env, '--run-dir', str(work / 'run')]))
    argv = ['execute', '--env', env, '--checkpoint', str(checkpoint), '--copies', str(COPIES)]
    argv += ['--episodes', str(EPISODES // 5)]
    extra = LOSSY_LINKS_ENVIRONMENT
    impairment = _impairment(fault)
    with (
        VirtualHosts(2, impairment) as hosts,
        _hosts_graph(hosts, domain, work, argv, {'agent0': 1, 'env0': 0}, extra) as group,
    ):
        codes = group.wait(['env0'], timeout_s=900)  # a fault path: the env ends on its episodes
        env_summary = summary_line(group.processes['env0'].output(), 'LIOM_ENV') or {}
        group.stop_all()
    link = json.loads(hosts.link_report.removeprefix('LIOM_LINK ')) if hosts.link_report else {}
    ticks = int(env_summary.get('ticks', 0))
    timeouts = int(env_summary.get('timeouts', 0))
    recovered = codes['env0'] == 0 and int(env_summary.get('episodes', 0)) >= EPISODES // 5
    detail = (
        f'{link.get("dropped", 0)} frames dropped by the links, round trip p50 '
        f'{env_summary.get("round_trip_ms_p50")} ms, p99 {env_summary.get("round_trip_ms_p99")} ms'
    )
    # Each timeout truncates every copy's episode; at most a tenth of the ticks may time out.
    figures = {
        'ticks': float(ticks),
        'frames_dropped': float(link.get('dropped', 0)),
        'round_trip_ms_p50': float(env_summary.get('round_trip_ms_p50') or 0.0),
    }
    lost, bound = timeouts * COPIES, ticks // 10 * COPIES
    return Outcome(fault, recovered, lost, bound, 'episodes', None, detail=detail, figures=figures)


def _lossy_training_fault(fault: Fault, work: Path, env: str, domain: int) -> Outcome:
    """The trainer on host 0, arena k on host k + 1, every link losing 5% and adding 20 ms each way."""
    argv = ['train', '--env', env, '--arenas', '2', '--copies', str(COPIES)]
    argv += ['--steps', str(LOSSY_TRAIN_STEPS), '--run-dir', str(work / 'run')]
    host_of = {'trainer': 0, 'env0': 1, 'agent0': 1, 'env1': 2, 'agent1': 2}
    extra = LOSSY_LINKS_ENVIRONMENT
    impairment = _impairment(fault)
    with (
        VirtualHosts(3, impairment) as hosts,
        _hosts_graph(hosts, domain, work, argv, host_of, extra) as group,
    ):
        codes = group.wait(['trainer'], timeout_s=LOSSY_TRAIN_LIMIT_S)
        group.stop_all()
        outputs = {name: process.output() for name, process in group.processes.items()}
    trainer = summary_line(outputs['trainer'], 'LIOM_TRAINER') or {}
    envs = [summary_line(outputs[f'env{k}'], 'LIOM_ENV') or {} for k in range(2)]
    link = json.loads(hosts.link_report.removeprefix('LIOM_LINK ')) if hosts.link_report else {}
    ticks = sum(int(e.get('ticks', 0)) for e in envs)
    timeouts = sum(int(e.get('timeouts', 0)) for e in envs)
    steps = int(trainer.get('steps', 0))
    wall = float(trainer.get('wall_time_s') or 0.0)
    recovered = codes['trainer'] == 0 and steps >= LOSSY_TRAIN_STEPS
    figures = {
        'steps': float(steps),
        'updates': float(trainer.get('updates', 0)),
        'steps_per_second': steps / wall if wall > 0 else 0.0,
        'frames_dropped': float(link.get('dropped', 0)),
    }
    detail = (
        f'{steps:,} steps in {wall:.0f} s ({figures["steps_per_second"]:.0f} steps/s), '
        f'{link.get("dropped", 0)} frames dropped by the links'
    )
    lost, bound = timeouts * COPIES, ticks // 10 * COPIES
    return Outcome(fault, recovered, lost, bound, 'episodes', None, detail=detail, figures=figures)


def run_fault(fault: Fault, work: Path, env: str = 'speaker_listener') -> Outcome:
    """Run one fault in ``work`` (a fresh directory) and return its outcome.

    Raises:
        RuntimeError: A network fault where virtual hosts cannot be made (see ``unavailable``).
    """
    work.mkdir(parents=True, exist_ok=True)
    reason = unavailable()
    if fault.target == 'network' and reason is not None:
        msg = f'{fault.name} needs virtual hosts: {reason}'
        raise RuntimeError(msg)
    # A domain of its own: a killed node stays on the graph until its DDS lease runs out, and
    # must not meet the next fault's nodes.
    with domain_id() as domain:
        if fault.target != 'network':
            return _kill_fault(fault, work, env, int(domain))
        if fault.action.startswith('partition'):
            return _partition_fault(fault, work, env, int(domain))
        run = _lossy_training_fault if fault.profile == 'train' else _lossy_fault
        return run(fault, work, env, int(domain))


def format_table(outcomes: Sequence[Outcome]) -> str:
    """The campaign's Markdown table, one row per fault."""
    rows = [
        '| profile | fault | recovered | lost | bound | time to recover | unreadable bags |',
        '|---|---|---|---:|---:|---:|---:|',
    ]
    for o in outcomes:
        target = '' if o.fault.target == 'network' else f' {o.fault.target}'
        seconds = 'n/a' if o.recover_s is None else f'{o.recover_s:.1f} s'
        rows.append(
            f'| {o.fault.profile} | {o.fault.action}{target} | {"yes" if o.recovered else "**no**"} | '
            f'{o.lost:,} {o.unit} | {o.bound:,} | {seconds} | {o.unreadable_bags} |'
        )
    return '\n'.join(rows)


def _stop_on_sigterm(signum: int, frame: FrameType | None) -> None:
    # As Ctrl-C does: the runs' processes and the virtual hosts are removed on the way out.
    raise KeyboardInterrupt


def _run(arguments: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    chosen = [f for f in FAULTS if not arguments.only or f.name in arguments.only]
    unknown = sorted(set(arguments.only) - {f.name for f in FAULTS})
    if unknown:
        print(
            f'liom faults: error: --only {unknown}: choose from {[f.name for f in FAULTS]}', file=sys.stderr
        )
        return 2
    # A fresh folder per campaign: a train run in an old one would resume where it ended.
    work = arguments.work / time.strftime('%Y%m%d_%H%M%S')
    outcomes = []
    for index, fault in enumerate(chosen):
        if fault.target == 'network' and unavailable() is not None:
            print(f'{fault.name}: skipped ({unavailable()})', flush=True)
            continue
        outcome = run_fault(fault, work / f'{index:02d}_{fault.name.replace("/", "_")}', arguments.env)
        outcomes.append(outcome)
        print(f'{fault.name}: {json.dumps(_as_json(outcome))}', flush=True)
    table = format_table(outcomes)
    print(table)
    if arguments.out is not None:
        arguments.out.parent.mkdir(parents=True, exist_ok=True)
        arguments.out.write_text(table + '\n')
    within = all(o.recovered and o.lost <= o.bound and o.unreadable_bags == 0 for o in outcomes)
    return 0 if within else 1


def _as_json(outcome: Outcome) -> dict[str, Any]:
    return {
        'recovered': outcome.recovered,
        'lost': outcome.lost,
        'bound': outcome.bound,
        'unit': outcome.unit,
        'recover_s': None if outcome.recover_s is None else round(outcome.recover_s, 2),
        'unreadable_bags': outcome.unreadable_bags,
        'detail': outcome.detail,
    }


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom faults``."""
    parser = commands.add_parser(
        'faults', help='kill -9 each node of each profile mid-run, cut the network; print what recovered'
    )
    parser.add_argument('--env', default='speaker_listener', help='environment of every run')
    parser.add_argument(
        '--only',
        nargs='*',
        default=[],
        help=f'faults to run (default: all): {", ".join(f.name for f in FAULTS)}',
    )
    parser.add_argument(
        '--work', type=Path, default=Path('runs/faults'), help='each campaign runs in a new dated folder here'
    )
    parser.add_argument('--out', type=Path, help='also write the table here (Markdown)')
    parser.set_defaults(run=_run)
