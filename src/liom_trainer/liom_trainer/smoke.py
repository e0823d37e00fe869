"""``liom-smoke``: the end-to-end check that the ROS side works on this machine.

Starts the smoke trainer, agent and env nodes as three processes talking over DDS in one arena,
waits for the env to finish its lockstep ticks and for the trainer to verify every answer, then
prints per-topic counts, the lockstep round-trip latency and a PASS/FAIL verdict.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from liom_trainer.processes import ProcessGroup, node_command

__all__ = ['main', 'summary_line']

_ARENA = '/arena_0'


def summary_line(output: str, tag: str) -> dict[str, Any] | None:
    """Return the JSON object of the last ``<tag> {...}`` line in a node's output, if any."""
    for line in reversed(output.splitlines()):
        if line.startswith(tag + ' '):
            parsed = json.loads(line[len(tag) + 1 :])
            return parsed if isinstance(parsed, dict) else None
    return None


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='liom-smoke', description=__doc__.splitlines()[0])
    parser.add_argument('--copies', type=int, default=10, help='environment copies in the arena')
    parser.add_argument('--ticks', type=int, default=200, help='lockstep ticks the env runs')
    parser.add_argument('--timeout', type=float, default=120.0, help='seconds before giving up')
    parser.add_argument('--log-dir', type=Path, default=None, help='where node logs go (default: a temp dir)')
    args = parser.parse_args(argv)
    if args.copies < 1 or args.ticks < 1:
        parser.error('--copies and --ticks must be >= 1')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the three smoke nodes and report; exit 0 on PASS."""
    args = _parse(argv)
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix='liom-smoke-'))
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ns = ['-r', f'__ns:={_ARENA}']
    with ProcessGroup(log_dir=log_dir, env=env) as group:
        group.start(
            'trainer',
            node_command(
                'liom_trainer',
                'smoke_trainer_node',
                [
                    *ns,
                    '-p',
                    f'expected_entries:={args.ticks * args.copies}',
                    '-p',
                    f'timeout_s:={args.timeout}',
                ],
            ),
        )
        group.start('agent', node_command('liom_agent_node', 'smoke_agent_node', ns))
        group.start(
            'env',
            node_command(
                'liom_env_node',
                'smoke_env_node',
                [
                    *ns,
                    '-p',
                    f'copies:={args.copies}',
                    '-p',
                    f'ticks:={args.ticks}',
                    '-p',
                    'wait_for_trainer:=true',
                ],
            ),
        )
        codes = group.wait(['env', 'trainer'], timeout_s=args.timeout + 10)
        codes.update(group.stop())
        outputs = {name: p.output() for name, p in group.processes.items()}

    env_summary = summary_line(outputs['env'], 'SMOKE_ENV')
    agent_summary = summary_line(outputs['agent'], 'SMOKE_AGENT')
    trainer_summary = summary_line(outputs['trainer'], 'SMOKE_TRAINER')
    print(
        f'LIOM smoke: env, agent and trainer nodes over DDS (ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}, '
        f'discovery {env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}), arena {_ARENA}, {args.copies} copies'
    )
    if env_summary and trainer_summary:
        published = env_summary['published']
        received = trainer_summary['received']
        print(f'  {"topic":<24}{"env published":>15}{"trainer received":>18}')
        for topic in received:
            print(f'  {topic:<24}{published.get(topic, "-")!s:>15}{received[topic]:>18}')
        print(
            f'  lockstep ticks answered {env_summary["ticks_answered"]}, timeouts {env_summary["timeouts"]}, '
            f'round trip p50 {env_summary["round_trip_ms_p50"]} ms, p99 {env_summary["round_trip_ms_p99"]} ms'
        )
        print(
            f'  entries joined and verified {trainer_summary["entries_joined"]} '
            f'(by model version {trainer_summary["entries_by_model_version"]}), '
            f'mismatches {trainer_summary["mismatches"]}'
        )
    if agent_summary:
        print(
            f'  agent applied model version {agent_summary["model_version"]}, '
            f'dropped {agent_summary["dropped"]}, rejected models {len(agent_summary["rejected_models"])}'
        )
    passed = (
        codes.get('env') == 0
        and codes.get('trainer') == 0
        and agent_summary is not None
        and agent_summary['model_version'] == 1
    )
    print(f'  node logs: {log_dir}')
    print('RESULT: PASS' if passed else f'RESULT: FAIL (exit codes {codes})')
    if not passed:
        for name, text in outputs.items():
            print(f'--- {name} ---\n{text[-3000:]}', file=sys.stderr)
    return 0 if passed else 1


if __name__ == '__main__':
    sys.exit(main())
