"""``liom ros-benchmark``: what the ROS graph costs, measured with real node processes over DDS.

Prints, for speaker-listener with a paper-sized LIOM model:

* the agent node's observation -> action latency (p50 / p99 of the env node's round trip: the
  tick published, the answer received), with 1 copy;
* lockstep environment steps/s over ROS with 1 and with 10 copies;
* online training throughput over ROS, as ``liom launch train`` runs it (env, paced agent and
  trainer node), exact on-policy (the default) and ``--pipelined``, each with its policy lag, as a
  fraction of the in-process trainer measured in the same run;
* the recorder's throughput and dropped messages (published minus recorded).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from liom_agent_node.agent_model import save_execution_checkpoint
from liom_env_node.environments import load_environment
from liom_trainer.benchmark import measure_training
from liom_trainer.config import TrainConfig
from liom_trainer.launch import initial_checkpoint, parse_launch, profile_commands
from liom_trainer.processes import ProcessGroup, node_command, ros_arguments, summary_line
from liom_trainer.training import build_learner

__all__ = ['add_parser']

ENV = 'speaker_listener'

_READERS = {'wait_for_readers': 2, 'wait_for_privileged_readers': 1}
"""The agent plus the trainer or the recorder, from the first tick."""


def _run_until(group: ProcessGroup, waits_for: str, timeout_s: float) -> None:
    group.wait([waits_for], timeout_s=timeout_s)
    group.stop()


def _summary(group: ProcessGroup, name: str, tag: str) -> dict[str, Any]:
    summary = summary_line(group.processes[name].output(), tag)
    if summary is None:
        msg = f'{name} printed no {tag} line:\n{group.processes[name].output()[-3000:]}'
        raise RuntimeError(msg)
    return summary


def _lockstep(
    work: Path, checkpoint: Path, copies: int, episodes: int, env: dict[str, str]
) -> dict[str, Any]:
    with ProcessGroup(log_dir=work / f'lockstep{copies}', env=env) as group:
        group.start(
            'agent',
            node_command(
                'liom_agent_node', 'agent_node', ros_arguments('/arena_0', {'checkpoint': checkpoint})
            ),
        )
        group.start(
            'env',
            node_command(
                'liom_env_node',
                'env_node',
                ros_arguments(
                    '/arena_0', {'copies': copies, 'episodes': episodes, 'publish_privileged': False}
                ),
            ),
        )
        _run_until(group, 'env', 600)
        return _summary(group, 'env', 'LIOM_ENV')


def _training(work: Path, steps: int, exact: bool, env: dict[str, str]) -> dict[str, Any]:
    """``liom launch train`` (one arena of 10 copies) for ``steps``: the trainer's summary."""
    name = 'exact' if exact else 'pipelined'
    argv = ['train', '--steps', str(steps), '--run-dir', str(work / f'run_{name}')]
    arguments = parse_launch(argv + ([] if exact else ['--pipelined']))
    arguments.checkpoint = initial_checkpoint(arguments)
    commands = profile_commands(arguments)
    with ProcessGroup(log_dir=work / f'training_{name}', env=env) as group:
        for process in ('trainer', 'agent0', 'env0'):  # the order of liom launch
            group.start(process, commands[process])
        _run_until(group, 'trainer', 900)
        return _summary(group, 'trainer', 'LIOM_TRAINER')


def _recording(
    work: Path, checkpoint: Path, episodes: int, env: dict[str, str]
) -> tuple[dict[str, Any], ...]:
    with ProcessGroup(log_dir=work / 'recording', env=env) as group:
        group.start(
            'recorder',
            node_command(
                'liom_trainer', 'recorder_node', ros_arguments(None, {'bag_dir': work, 'name': 'bench'})
            ),
        )
        deadline = time.monotonic() + 60
        while 'recording' not in group.processes['recorder'].output() and time.monotonic() < deadline:
            time.sleep(0.1)
        group.start(
            'agent',
            node_command(
                'liom_agent_node', 'agent_node', ros_arguments('/arena_0', {'checkpoint': checkpoint})
            ),
        )
        group.start(
            'env',
            node_command(
                'liom_env_node',
                'env_node',
                ros_arguments('/arena_0', {'copies': 10, 'episodes': episodes, **_READERS}),
            ),
        )
        group.wait(['env'], timeout_s=600)
        time.sleep(1.0)  # the last messages in flight
        group.stop()
        return (
            _summary(group, 'env', 'LIOM_ENV'),
            _summary(group, 'agent', 'LIOM_AGENT'),
            _summary(group, 'recorder', 'LIOM_RECORDER'),
        )


def _run(arguments: argparse.Namespace) -> int:
    work = Path(tempfile.mkdtemp(prefix='liom-ros-benchmark-'))
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    spec = load_environment(ENV)
    checkpoint = work / 'agent.npz'
    save_execution_checkpoint(checkpoint, build_learner(TrainConfig(env=ENV), spec, spec.spaces()).model)
    print(
        f'# liom ros-benchmark: {ENV}, LIOM (paper sizes), ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}, '
        f'discovery {env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}; logs in {work}',
        flush=True,
    )
    one = _lockstep(work, checkpoint, 1, arguments.episodes, env)
    ten = _lockstep(work, checkpoint, 10, arguments.episodes * 10, env)
    exact = _training(work, arguments.train_steps, True, env)
    pipelined = _training(work, arguments.train_steps, False, env)
    in_process = measure_training(ENV, 'liom', True, arguments.seconds).steps_per_second
    env_summary, agent, recorded = _recording(work, checkpoint, arguments.episodes * 10, env)
    expected = {f'/arena_0/{topic}': count for topic, count in env_summary['published'].items()}
    expected['/arena_0/agent/action'] = expected['/arena_0/agent/embedding'] = agent['ticks_answered']
    got = recorded['messages']
    dropped = sum(max(0, count - got.get(topic, 0)) for topic, count in expected.items())
    total = sum(got.values())
    duration = env_summary['ticks'] * 10 / env_summary['steps_per_second']
    latency = f'{one["round_trip_ms_p50"]:.2f} / {one["round_trip_ms_p99"]:.2f} ms'
    rows = [
        (f'agent node observation -> action, p50 / p99 (1 copy, {one["ticks"]} ticks)', latency),
        ('lockstep steps/s over ROS, 1 copy', f'{one["steps_per_second"]:,.0f}'),
        ('lockstep steps/s over ROS, 10 copies', f'{ten["steps_per_second"]:,.0f}'),
        (f'in-process trainer, steps/s (same run, {arguments.seconds:g} s)', f'{in_process:,.0f}'),
    ]
    for label, trained in (('exact on-policy', exact), ('pipelined', pipelined)):
        rate = trained['steps'] / trained['wall_time_s']
        lag = f'policy lag mean {trained["policy_lag_mean"]:.2f}, max {trained["policy_lag_max"]}'
        rows += [
            (
                f'online training over ROS, {label}, steps/s ({trained["steps"]:,} steps; {lag})',
                f'{rate:,.0f}',
            ),
            (f'ROS training / in-process, {label}', f'{rate / in_process:.0%}'),
        ]
    rows += [
        (f'recorder, messages/s ({total:,} messages)', f'{total / duration:,.0f}'),
        ('recorder, dropped messages', str(dropped)),
    ]
    print('| measure | value |')
    print('|---|---:|')
    for name, value in rows:
        print(f'| {name} | {value} |')
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom ros-benchmark``."""
    parser = commands.add_parser(
        'ros-benchmark', help='latency, lockstep rate, ROS training and recorder throughput'
    )
    parser.add_argument(
        '--episodes', type=int, default=20, help='episodes of the 1-copy runs (x10 with 10 copies)'
    )
    parser.add_argument('--train-steps', type=int, default=50_000, help='steps of the online training run')
    parser.add_argument('--seconds', type=float, default=8.0, help='timed budget of the in-process trainer')
    parser.set_defaults(run=_run)
