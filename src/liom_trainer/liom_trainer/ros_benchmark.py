"""``liom ros-benchmark``: what the ROS graph costs, measured with real node processes over DDS.

Prints, for speaker-listener with a paper-sized LIOM model:

* the agent node's observation -> action latency (p50 / p99 of the env node's round trip: the
  tick published, the answer received), with 1 copy;
* lockstep environment steps/s over ROS with 1 and with 10 copies;
* online training throughput over ROS, as ``liom launch train`` runs it (env, paced agent and
  trainer node), exact on-policy (the default) and ``--pipelined``, each with its policy lag, as a
  fraction of the in-process trainer measured in the same run;
* the recorder's throughput and dropped messages (published minus recorded).

Every measurement runs a profile exactly as ``liom launch`` does (execute with 1 and 10 copies,
train, record).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

from liom_agent_node.agent_model import save_execution_checkpoint
from liom_env_node.environments import load_environment
from liom_trainer.benchmark import measure_training
from liom_trainer.config import TrainConfig
from liom_trainer.launch import (
    SUMMARY_TAGS,
    initial_checkpoint,
    node_kind,
    parse_launch,
    profile_commands,
    start_order,
    stop_order,
)
from liom_trainer.processes import ProcessGroup, summary_line
from liom_trainer.training import build_learner

__all__ = ['add_parser']

ENV = 'speaker_listener'


def _profile(
    work: Path, name: str, argv: list[str], ends: str, env: dict[str, str]
) -> dict[str, dict[str, Any]]:
    """Run ``liom launch <argv>`` (logs in ``work/name``) until ``ends`` exits; every process's summary.

    ``argv`` names no ``--checkpoint`` for execute and record: the agents run ``work/agent.npz``.
    """
    arguments = parse_launch(argv)
    if arguments.checkpoint is None:
        arguments.checkpoint = (
            initial_checkpoint(arguments) if arguments.profile == 'train' else work / 'agent.npz'
        )
    commands = profile_commands(arguments)
    with ProcessGroup(log_dir=work / name, env=env, stop_stages=stop_order) as group:
        for process in start_order(commands):
            group.start(process, commands[process])
        group.wait([ends], timeout_s=900)
        group.stop_all()
        summaries = {}
        for process, started in group.processes.items():
            tag = SUMMARY_TAGS[node_kind(process)]
            summary = summary_line(started.output(), tag)
            if summary is None:
                msg = f'{process} printed no {tag} line:\n{started.output()[-3000:]}'
                raise RuntimeError(msg)
            summaries[process] = summary
        return summaries


def _training(work: Path, steps: int, exact: bool, env: dict[str, str]) -> dict[str, Any]:
    """``liom launch train`` (one arena of 10 copies) for ``steps``: the trainer's summary."""
    name = 'exact' if exact else 'pipelined'
    argv = ['train', '--steps', str(steps), '--run-dir', str(work / f'run_{name}')]
    return _profile(work, f'training_{name}', argv + ([] if exact else ['--pipelined']), 'trainer', env)[
        'trainer'
    ]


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
    episodes = str(arguments.episodes)
    one = _profile(work, 'lockstep1', ['execute', '--copies', '1', '--episodes', episodes], 'env0', env)[
        'env0'
    ]
    episodes = str(arguments.episodes * 10)
    ten = _profile(work, 'lockstep10', ['execute', '--copies', '10', '--episodes', episodes], 'env0', env)[
        'env0'
    ]
    exact = _training(work, arguments.train_steps, True, env)
    pipelined = _training(work, arguments.train_steps, False, env)
    in_process = measure_training(ENV, 'liom', True, arguments.seconds).steps_per_second
    recording = _profile(
        work, 'recording', ['record', '--episodes', episodes, '--bag-dir', str(work)], 'env0', env
    )
    env_summary, agent, recorded = recording['env0'], recording['agent0'], recording['recorder']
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
