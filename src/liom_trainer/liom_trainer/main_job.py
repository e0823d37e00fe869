"""The main job: train LIOM and NOM on speaker-listener, then execute both through the ROS graph.

1. ``liom train`` (the in-process fast trainer) trains a LIOM and a NOM agent on speaker-listener,
   side by side, with the options that keep training stable here (resumable: a finished run is
   not trained again).
2. Each trained agent then plays through the ROS graph: an env node (10 copies, all ten speakers)
   and an agent node that subscribes to its local topics only, with a recorder writing every
   topic into an MCAP bag under ``bags/``.
3. It prints LIOM's and NOM's returns over ROS, the bags and their message counts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from liom_trainer.bags import message_counts
from liom_trainer.processes import ProcessGroup, node_command
from liom_trainer.smoke import summary_line

__all__ = ['main']

OPTIONS = ['--reward-scale', '0.1', '--bootstrap-truncated', '--mmd-weight', '3']


def _train(runs: Path, steps: int) -> None:
    processes = []
    for method in ('liom', 'nom'):
        argv = [sys.executable, '-m', 'liom_trainer.cli', 'train', '--env', 'speaker_listener']
        argv += ['--method', method, '--seed', '0', '--steps', str(steps), *OPTIONS]
        argv += ['--run-dir', str(runs / method), '--no-progress']
        log = (runs / f'{method}.log').open('w')
        processes.append((method, subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT), log))
    for method, process, log in processes:
        code = process.wait()
        log.close()
        if code != 0:
            msg = f'training {method} failed (exit {code}); see {runs / f"{method}.log"}'
            raise RuntimeError(msg)
        print(f'  {(runs / f"{method}.log").read_text().strip().splitlines()[-1]}', flush=True)


def _execute(checkpoint: Path, bag: Path, episodes: int, log_dir: Path) -> dict[str, Any]:
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    arena = ['-r', '__ns:=/arena_0']
    with ProcessGroup(log_dir=log_dir, env=env) as group:
        recorder = group.start(
            'recorder',
            node_command(
                'liom_trainer', 'recorder_node', ['-p', f'bag_dir:={bag.parent}', '-p', f'name:={bag.name}']
            ),
        )
        deadline = time.monotonic() + 60
        while 'recording' not in recorder.output():
            if time.monotonic() > deadline or recorder.returncode() is not None:
                msg = f'the recorder did not start:\n{recorder.output()[-2000:]}'
                raise RuntimeError(msg)
            time.sleep(0.1)
        time.sleep(1.0)  # let its subscriptions be discovered before the first tick
        agent = group.start(
            'agent',
            node_command('liom_agent_node', 'agent_node', [*arena, '-p', f'checkpoint:={checkpoint}']),
        )
        env_node = group.start(
            'env',
            node_command(
                'liom_env_node',
                'env_node',
                [*arena, '-p', 'copies:=10', '-p', f'episodes:={episodes}', '-p', 'seed:=7'],
            ),
        )
        group.wait(['env'], timeout_s=600)
        time.sleep(1.0)  # the last messages in flight
        group.stop()
        summaries = {
            name: summary_line(process.output(), tag)
            for name, process, tag in (
                ('env', env_node, 'LIOM_ENV'),
                ('agent', agent, 'LIOM_AGENT'),
                ('recorder', recorder, 'LIOM_RECORDER'),
            )
        }
    missing = [name for name, summary in summaries.items() if summary is None]
    if missing:
        msg = f'{missing} printed no summary; logs in {log_dir}'
        raise RuntimeError(msg)
    return summaries


def main(argv: Sequence[str] | None = None) -> int:
    """Run the main job; exit 0 when both agents played their episodes over ROS and the bags read back."""
    parser = argparse.ArgumentParser(prog='liom-main-job', description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=1_000_000, help='training steps of each agent')
    parser.add_argument('--episodes', type=int, default=200, help='episodes each agent plays over ROS')
    parser.add_argument('--runs', type=Path, default=Path('runs/main_job'), help='training runs go here')
    parser.add_argument('--bags', type=Path, default=Path('bags'), help='bags go here')
    args = parser.parse_args(argv)
    args.runs.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    print(
        f'LIOM main job: train LIOM and NOM on speaker-listener ({args.steps:,} steps each, in-process)',
        flush=True,
    )
    _train(args.runs, args.steps)
    stamp = time.strftime('%Y%m%d_%H%M%S')
    results = {}
    for method in ('liom', 'nom'):
        bag = args.bags / f'main_job_{stamp}_{method}'
        print(
            f'executing {method} through the ROS graph: env node (10 copies, ten speakers) + agent node '
            f'(local topics only) + recorder -> {bag}',
            flush=True,
        )
        results[method] = _execute(
            args.runs / method / 'agent.npz', bag, args.episodes, args.runs / f'ros_{method}'
        )
        results[method]['bag'] = bag
    print()
    print('| agent | episodes over ROS | return (mean) | timeouts | dropped answers |')
    print('|---|---:|---:|---:|---:|')
    for method, result in results.items():
        env_summary = result['env']
        figures = [env_summary['episodes'], f'{env_summary["return_mean"]:.2f}', env_summary['timeouts']]
        figures.append(sum(env_summary['dropped'].values()))
        print(f'| {method} | ' + ' | '.join(str(f) for f in figures) + ' |')
    for method, result in results.items():
        counts = message_counts(result['bag'])
        print(f'bag {result["bag"]} ({method}): ' + json.dumps(dict(sorted(counts.items()))))
    print(f'main job finished in {time.monotonic() - started:.0f} s')
    ok = all(r['env']['episodes'] >= args.episodes and r['env']['timeouts'] == 0 for r in results.values())
    print('RESULT: ' + ('PASS' if ok else 'FAIL'))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
