"""``liom launch PROFILE``: start the nodes of a profile, supervise them, tear them down on Ctrl-C.

Profiles (each arena is one env node and one agent node in namespace ``/arena_<k>``):

* ``execute``: env + agent nodes; the agent sees its local topics only (privileged topics off);
* ``train``: env + agent nodes with the privileged topics, and one trainer node for all arenas
  (the agents pace themselves to the trainer's model updates, see ``--pipelined``; the
  trainer starts from ``--preset``'s settings);
* ``record``: ``execute`` or ``train`` (``--train``) plus a recorder of every LIOM topic.

The run ends when the env nodes have played ``--episodes`` episodes (execute) or the trainer has
trained ``--steps`` steps (train), or on Ctrl-C / SIGTERM; every process is then stopped (SIGINT,
then SIGTERM, then SIGKILL) and the nodes' summary lines are printed. While it runs, every
``--status-every`` seconds it prints one status line per node, read from the ``LIOM_STATUS``
lines the nodes print (their ``status_period_s``). With ``--views HZ`` the env nodes publish their
arena view and a LIOM trainer its embedding view that often, and with ``--tensorboard DIR`` the
trainer logs for TensorBoard (``docs/views.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from types import FrameType
from typing import Any

from liom_agent_node.agent_model import load_execution_checkpoint, save_execution_checkpoint
from liom_env_node.arena_markers import require_view
from liom_env_node.environments import load_environment
from liom_env_node.pettingzoo_vector import make_vector_env
from liom_msgs_py.archive import ArchiveError
from liom_msgs_py.spinning import STATUS_TAG
from liom_trainer.config import PRESETS, TrainConfig, step_count
from liom_trainer.processes import ProcessGroup, node_command, ros_arguments, ros_domain, summary_line
from liom_trainer.training import build_learner

__all__ = [
    'START_ORDER',
    'STOP_GRACE_S',
    'add_parser',
    'check_arguments',
    'initial_checkpoint',
    'last_line',
    'node_kind',
    'parse_launch',
    'profile_commands',
    'read_summaries',
    'start_order',
    'status_text',
    'stop_order',
]

STOP_GRACE_S = 10.0
"""How long a stopped node has to exit before the next signal: above the env node's 4 s bound on
its final flush (``flush_timeout_s``), with room left for a loaded machine's teardown."""

START_ORDER = ('recorder', 'trainer', 'agent', 'env')
"""The node kinds in the order a profile starts them; it stops them in the reverse order."""

SUMMARY_TAGS = {
    'env': 'LIOM_ENV',
    'agent': 'LIOM_AGENT',
    'trainer': 'LIOM_TRAINER',
    'recorder': 'LIOM_RECORDER',
}


def profile_commands(arguments: argparse.Namespace) -> dict[str, list[str]]:
    """The processes of the chosen profile: name -> argv."""
    training = arguments.profile == 'train' or (arguments.profile == 'record' and arguments.train)
    arenas = [f'/arena_{k}' for k in range(arguments.arenas)]
    commands: dict[str, list[str]] = {}
    rollout = TrainConfig().rollout_length
    # Exact on-policy: each arena waits for the update learned from its last chunk (lag 0, as
    # in-process); pipelined: it collects the next chunk meanwhile (lag about 1).
    chunks_ahead = arguments.publish_every + (1 if arguments.pipelined else 0)
    status: dict[str, object] = (
        {'status_period_s': float(arguments.status_every)} if arguments.status_every > 0 else {}
    )
    for index, arena in enumerate(arenas):
        env_parameters: dict[str, object] = {
            'environment': arguments.env,
            'copies': arguments.copies,
            'seed': arguments.seed + index,
            'publish_privileged': training or arguments.profile == 'record',
            'episodes': 0 if training else arguments.episodes,
            # A fault path only (a hung agent): while training, an answer waits for the
            # trainer's update, however slow the machine.
            'action_timeout_s': 30.0 if training else 5.0,
            # The agent, plus the trainer and the recorder when they run, read from the first tick.
            'wait_for_readers': 1 + int(training) + int(arguments.profile == 'record'),
            'wait_for_privileged_readers': int(training and arguments.method == 'liom')
            + int(arguments.profile == 'record'),
            **status,
        }
        if arguments.opponent_ids:
            env_parameters['opponent_ids'] = arguments.opponent_ids
        if arguments.views > 0:
            env_parameters['markers_hz'] = arguments.views
        agent_parameters: dict[str, object] = {
            'checkpoint': str(arguments.checkpoint),
            'seed': arguments.seed + index,
            # The env, plus the trainer and the recorder when they run, read from the first answer.
            'wait_for_readers': 1 + int(training) + int(arguments.profile == 'record'),
            'wait_for_embedding_readers': int(arguments.profile == 'record'),
            **status,
        }
        if training:
            agent_parameters['ticks_ahead'] = rollout * chunks_ahead
        commands[f'env{index}'] = node_command(
            'liom_env_node', 'env_node', ros_arguments(arena, env_parameters)
        )
        commands[f'agent{index}'] = node_command(
            'liom_agent_node', 'agent_node', ros_arguments(arena, agent_parameters)
        )
    if training:
        trainer: dict[str, object] = {
            'env': arguments.env,
            'method': arguments.method,
            'seed': arguments.seed,
            'arenas': arenas,
            'run_dir': str(arguments.run_dir),
            'total_steps': arguments.steps,
            'publish_every_updates': arguments.publish_every,
            'preset': arguments.preset,
            **status,
        }
        if arguments.views > 0 and arguments.method == 'liom':  # NOM has no embedding
            trainer['embedding_view_hz'] = arguments.views
        if arguments.tensorboard is not None:
            trainer['tensorboard_dir'] = str(arguments.tensorboard)
        commands['trainer'] = node_command('liom_trainer', 'trainer_node', ros_arguments(None, trainer))
    if arguments.profile == 'record':
        recorder: dict[str, object] = {'arenas': arenas, 'bag_dir': str(arguments.bag_dir), **status}
        commands['recorder'] = node_command('liom_trainer', 'recorder_node', ros_arguments(None, recorder))
    return commands


def node_kind(name: str) -> str:
    """The kind of a profile's process (``'env'`` for ``'env1'``), as :data:`SUMMARY_TAGS` keys it."""
    return name.rstrip('0123456789')


def start_order(commands: dict[str, list[str]]) -> list[str]:
    """The profile's process names in start order.

    The recorder first, so that it hears the first messages; the trainer before the agents; the
    env nodes last.
    """
    return sorted(commands, key=lambda name: START_ORDER.index(node_kind(name)))


def stop_order(names: Iterable[str]) -> list[list[str]]:
    """The profile's processes in the stages they are stopped in, each after the one before.

    The reverse of :func:`start_order`: the env nodes first, since at exit each waits for every
    reader to acknowledge its last messages, which a reader stopped at the same moment may never
    do; then the agents, the trainer, and the recorder last, so that it keeps everything sent.
    """
    chosen = list(names)
    stages = [[n for n in chosen if node_kind(n) == kind] for kind in reversed(START_ORDER)]
    return [stage for stage in stages if stage]


def initial_checkpoint(arguments: argparse.Namespace) -> Path:
    """Write the trainer's initial model (its seed's) as the agents' checkpoint; return its path.

    The agents of a training run act with the trainer's models from the first tick; this file
    only gives them the model's shapes and the weights the trainer starts from.
    """
    config = TrainConfig.from_preset(
        arguments.preset, env=arguments.env, method=arguments.method, seed=arguments.seed
    )
    spec = load_environment(config.env)
    path = Path(arguments.run_dir) / 'initial_agent.npz'
    path.parent.mkdir(parents=True, exist_ok=True)
    save_execution_checkpoint(path, build_learner(config, spec, spec.spaces()).model)
    return path


def check_arguments(arguments: argparse.Namespace) -> None:
    """Check what can be checked before any node starts; raise with one line naming the problem.

    A node would refuse the same mistakes, but only after the profile started, with its message
    in a log file; here they are refused before anything runs. The train profile without
    ``--checkpoint`` gets its initial model here (:func:`initial_checkpoint`).

    Raises:
        ValueError: A count is out of range, the environment or an opponent id does not exist,
            or the checkpoint is missing, unreadable, or of another environment or method.
    """
    for name in ('arenas', 'copies'):
        if getattr(arguments, name) < 1:
            msg = f'--{name} must be at least 1, got {getattr(arguments, name)}'
            raise ValueError(msg)
    if arguments.respawn < 0 or not arguments.respawn_delay >= 0:
        msg = (
            f'--respawn and --respawn-delay must be >= 0, got {arguments.respawn}, {arguments.respawn_delay}'
        )
        raise ValueError(msg)
    if arguments.episodes < 0:
        msg = f'--episodes must be at least 0 (0: until stopped), got {arguments.episodes}'
        raise ValueError(msg)
    if not arguments.status_every >= 0:
        msg = f'--status-every must be >= 0 (0: no status lines), got {arguments.status_every}'
        raise ValueError(msg)
    if not arguments.views >= 0:
        msg = f'--views must be >= 0 (0: no views), got {arguments.views}'
        raise ValueError(msg)
    try:
        spec = load_environment(arguments.env)
    except ValueError as error:
        msg = f'--env: {error}'
        raise ValueError(msg) from error
    if arguments.views > 0:
        try:
            require_view(make_vector_env(spec, 1))
        except ValueError as error:
            msg = f'--views: {error}'
            raise ValueError(msg) from error
    known = len(spec.make_opponents())
    unknown = [i for i in arguments.opponent_ids if not 0 <= i < known]
    if unknown:
        msg = f'--opponent-ids: {unknown} do not exist; {spec.name} has opponents 0 to {known - 1}'
        raise ValueError(msg)
    if arguments.checkpoint is None:
        if arguments.profile != 'train':
            msg = f'{arguments.profile} needs --checkpoint (the agent.npz of a liom train run)'
            raise ValueError(msg)
        arguments.checkpoint = initial_checkpoint(arguments)
    if not arguments.checkpoint.is_file():
        msg = f'--checkpoint {arguments.checkpoint}: no such file (the agent.npz of a liom train run)'
        raise ValueError(msg)
    try:
        config = load_execution_checkpoint(arguments.checkpoint).config
    except ArchiveError as error:
        msg = f'--checkpoint: {error}'
        raise ValueError(msg) from error
    training = arguments.profile == 'train' or (arguments.profile == 'record' and arguments.train)
    if config.environment != spec.name or (training and config.method != arguments.method):
        wanted = f'--env {spec.name}' + (f' and --method {arguments.method}' if training else '')
        msg = (
            f'--checkpoint {arguments.checkpoint} is a {config.method!r} model of '
            f'{config.environment!r}; this launch has {wanted}'
        )
        raise ValueError(msg)


def _run(arguments: argparse.Namespace) -> int:
    check_arguments(arguments)
    commands = profile_commands(arguments)
    stop = {'now': False}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop['now'] = True

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    log_dir = Path(arguments.log_dir) / time.strftime(f'{arguments.profile}_%Y%m%d_%H%M%S')
    codes: dict[str, int | None] = {}
    error: str | None = None
    try:
        with (
            ros_domain(arguments.domain) as (domain, chosen),
            ProcessGroup(
                log_dir=log_dir,
                env={**os.environ, 'ROS_DOMAIN_ID': str(domain)},
                grace_s=STOP_GRACE_S,
                stop_stages=stop_order,
            ) as group,
        ):
            for name in start_order(commands):
                group.start(name, commands[name])
            print(
                f'liom launch {arguments.profile}: {", ".join(commands)} in ROS domain {domain} '
                f'({chosen}; logs in {log_dir})',
                flush=True,
            )
            error, restarts = _supervise(group, arguments, stop)
            codes = group.stop_all()
            for name, process in group.processes.items():
                summary = summary_line(process.output(), SUMMARY_TAGS[node_kind(name)])
                restarted = f' after {restarts[name]} restart(s)' if restarts[name] else ''
                if summary is not None:
                    print(f'{name}: exit {codes[name]}{restarted}, {json.dumps(summary)}')
                else:  # it stopped before its summary: its last words say why
                    words = last_line(process.output())
                    print(f'{name}: exit {codes[name]}{restarted}, no summary; its last line: {words}')
            print(_outputs(arguments, group, log_dir))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if error is not None:
        print(f'liom launch: error: {error}; the profile was stopped (logs in {log_dir})', file=sys.stderr)
        return 1
    return 0 if all(code == 0 for code in codes.values()) else 1


def _supervise(
    group: ProcessGroup, arguments: argparse.Namespace, stop: dict[str, bool]
) -> tuple[str | None, dict[str, int]]:
    """Watch the profile until it is done, stopped, or a node fails for good.

    A node that exits with an error is started again after ``--respawn-delay`` seconds, at most
    ``--respawn`` times (as ROS 2 launch's ``respawn``); a bad configuration (exit code 2) never is,
    since it would fail the same way. Returns the failure that ended the profile (``None``: it
    finished or was stopped) and the restarts of each node.
    """
    names = list(group.processes)
    ends = ['trainer'] if 'trainer' in names else [n for n in names if n.startswith('env')]
    restarts = dict.fromkeys(names, 0)
    due: dict[str, float] = {}
    """Node -> when it is restarted."""
    started = time.monotonic()
    next_status = started + arguments.status_every
    while not stop['now']:
        now = time.monotonic()
        if arguments.status_every > 0 and now >= next_status:
            next_status += arguments.status_every
            _print_statuses(group, now - started)
        for name in [n for n, at in due.items() if at <= now]:
            del due[name]
            group.restart(name)
        if not due and all(group.processes[n].returncode() == 0 for n in ends):
            return None, restarts
        for name, process in group.processes.items():
            code = process.returncode()
            if code in (None, 0) or name in due:
                continue
            if code != 2 and restarts[name] < arguments.respawn:
                restarts[name] += 1
                print(
                    f'liom launch: {name} {_exit_reason(code)}; restarting it in {arguments.respawn_delay} s '
                    f'(restart {restarts[name]} of {arguments.respawn})',
                    flush=True,
                )
                due[name] = now + arguments.respawn_delay
                continue
            reason = f'{name} {_exit_reason(code)}'
            if code == 2:
                return f'{reason} (a bad configuration: {last_line(process.output())})', restarts
            if arguments.respawn:
                return f'{reason} after {restarts[name]} restart(s), the most --respawn allows', restarts
            return f'{reason} (pass --respawn N to restart crashed nodes)', restarts
        time.sleep(0.1)
    return None, restarts


def status_text(name: str, status: dict[str, Any]) -> str:
    """One line saying how far node ``name`` is, from its latest ``LIOM_STATUS`` fields."""
    kind = node_kind(name)
    if kind == 'env':
        return (
            f'{status["episodes"]:,} episodes (mean return {_mean(status["return_mean"])}), '
            f'{status["ticks"]:,} ticks, {status["timeouts"]} timeouts'
        )
    if kind == 'agent':
        return f'{status["ticks_answered"]:,} ticks answered, model version {status["model_version"]}'
    if kind == 'trainer':
        return (
            f'step {status["steps"]:,}, {status["updates"]:,} updates, mean return of the last 100 '
            f'episodes {_mean(status["recent_return"])}'
        )
    if kind == 'recorder':
        return f'{sum(status["messages"].values()):,} messages in {status["bag"]}'
    msg = f'no status format for node {name!r}'
    raise ValueError(msg)


def _outputs(arguments: argparse.Namespace, group: ProcessGroup, log_dir: Path) -> str:
    """Where the profile's results went: the trained model, the bag, the nodes' logs."""
    places = []
    if 'trainer' in group.processes:
        run_dir = Path(arguments.run_dir)
        places.append(f'model {run_dir / "agent.npz"} (resumable checkpoint {run_dir / "checkpoint.npz"})')
    if 'recorder' in group.processes:
        recorder = summary_line(group.processes['recorder'].output(), SUMMARY_TAGS['recorder'])
        if recorder is None:
            places.append('a bag that was not closed (liom recover-bag)')
        else:
            places.append(f'bag {recorder["bag"]}')
    places.append(f'logs {log_dir}')
    return f'liom launch {arguments.profile}: outputs: {"; ".join(places)}'


def _mean(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.2f}'


def _print_statuses(group: ProcessGroup, elapsed_s: float) -> None:
    for name, process in group.processes.items():
        if process.returncode() is not None:
            text = f'exited ({process.returncode()})'
        else:
            output = process.output()
            # Only whole lines: the node may be writing its next one.
            status = summary_line(output[: output.rfind('\n') + 1], STATUS_TAG)
            text = 'starting' if status is None else status_text(name, status)
        print(f'liom launch [{elapsed_s:.0f} s] {name}: {text}', flush=True)


def _exit_reason(code: int) -> str:
    if code < 0:
        return f'was killed by {signal.Signals(-code).name}'
    return f'exited with code {code}'


def parse_launch(argv: list[str]) -> argparse.Namespace:
    """The arguments of ``liom launch <argv>``, with the command line's defaults."""
    parser = argparse.ArgumentParser(prog='liom')
    add_parser(parser.add_subparsers(dest='command', required=True))
    return parser.parse_args(['launch', *argv])


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom launch``."""
    parser = commands.add_parser('launch', help='start a profile of ROS nodes (execute, train, record)')
    parser.add_argument('profile', choices=['execute', 'train', 'record'], help='which nodes to start')
    parser.add_argument('--env', default='speaker_listener', help='environment of every arena')
    parser.add_argument(
        '--checkpoint',
        type=Path,
        help="execution checkpoint the agents run (train: default the trainer's initial model)",
    )
    parser.add_argument(
        '--arenas', type=int, default=1, help='env + agent node pairs, /arena_0 .. /arena_<n-1>'
    )
    parser.add_argument('--copies', type=int, default=10, help='environment copies per arena')
    parser.add_argument(
        '--opponent-ids', type=int, nargs='*', default=[], help='opponents to draw from (default: all)'
    )
    parser.add_argument('--episodes', type=int, default=100, help='execute: episodes each env node plays')
    parser.add_argument('--seed', type=int, default=0, help='seed of arena 0 (arena k uses seed + k)')
    parser.add_argument('--train', action='store_true', help='record: record a training run instead')
    parser.add_argument('--method', default='liom', choices=['liom', 'nom'], help='train: learner')
    parser.add_argument(
        '--steps', type=step_count, default=200_000, help='train: environment steps to train for'
    )
    parser.add_argument(
        '--preset', default='default', choices=PRESETS, help="train: the trainer's settings (trainer README)"
    )
    parser.add_argument(
        '--publish-every', type=int, default=1, help='train: updates between model publications'
    )
    parser.add_argument(
        '--pipelined',
        action='store_true',
        help='train: each arena collects its next chunk while the trainer learns from the last '
        '(policy lag about 1 update; faster than the default, exact on-policy pacing)',
    )
    parser.add_argument(
        '--run-dir', type=Path, default=Path('runs/ros'), help="train: the trainer's checkpoints"
    )
    parser.add_argument(
        '--tensorboard',
        type=Path,
        metavar='DIR',
        help='train: the trainer logs its losses, return and steps/s for TensorBoard here',
    )
    parser.add_argument('--bag-dir', type=Path, default=Path('bags'), help='record: where the bag goes')
    parser.add_argument('--log-dir', type=Path, default=Path('runs/launch-logs'), help="the nodes' output")
    parser.add_argument(
        '--domain',
        type=int,
        default=None,
        help="ROS domain id of the profile (default: the shell's ROS_DOMAIN_ID, else a free one)",
    )
    parser.add_argument(
        '--respawn',
        type=int,
        default=0,
        help='restart a node that crashes at most this many times (0: never)',
    )
    parser.add_argument(
        '--respawn-delay', type=float, default=1.0, help='seconds before a crashed node is restarted'
    )
    parser.add_argument(
        '--status-every',
        type=float,
        default=30.0,
        help='seconds between the status lines of the nodes while they run (0: none)',
    )
    parser.add_argument(
        '--views',
        type=float,
        default=0.0,
        metavar='HZ',
        help='publish the arena views (train with liom: also the embedding views) this often (0: off)',
    )
    parser.set_defaults(run=_run)


def read_summaries(output: str) -> dict[str, dict[str, Any]]:
    """Each node's exit code and summary from the final lines of ``liom launch``'s output.

    Returns:
        Node name -> ``{'exit': code, 'summary': {...}}`` (an empty summary for a node that
        stopped before printing one).
    """
    found: dict[str, dict[str, Any]] = {}
    for line in output.splitlines():
        name, separator, rest = line.partition(': exit ')
        if not separator or node_kind(name) not in SUMMARY_TAGS:
            continue
        code, _, summary = rest.partition(', ')
        found[name] = {
            'exit': int(code.split()[0]),
            'summary': json.loads(summary) if summary.startswith('{') else {},
        }
    return found


def last_line(output: str) -> str:
    """The last non-empty line of a node's output (``'(no output)'`` without one)."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    return lines[-1] if lines else '(no output)'
