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
import csv
import io
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from liom_msgs_py.archive import ArchiveError
from liom_trainer.bags import message_counts
from liom_trainer.checkpoint import read_checkpoint_progress
from liom_trainer.config import step_count
from liom_trainer.processes import ProcessGroup, node_command, ros_arguments, ros_domain, summary_line

__all__ = ['main']


def _check_earlier_runs(runs: Path, steps: int) -> None:
    """Refuse runs in ``runs`` trained past ``steps``: their agents are not the ones asked for.

    A run with fewer steps is resumed to ``steps`` (compatible); one with more would be reused as
    it is, which the header's step count would misstate.
    """
    for method in ('liom', 'nom'):
        checkpoint = runs / method / 'checkpoint.npz'
        if checkpoint.exists():
            done = read_checkpoint_progress(checkpoint).step
            if done > steps:
                msg = (
                    f'{runs / method} holds a {method} agent trained to {done:,} steps, more than the '
                    f'--steps {steps:,} asked for; pass --runs DIR for new runs, or remove {runs}'
                )
                raise ValueError(msg)


def _train(runs: Path, steps: int) -> None:
    processes = []
    for method in ('liom', 'nom'):
        argv = [sys.executable, '-m', 'liom_trainer.cli', 'train', '--env', 'speaker_listener']
        argv += [
            '--method',
            method,
            '--seed',
            '0',
            '--steps',
            str(steps),
        ]
        argv += ['--run-dir', str(runs / method), '--no-progress']
        log = (runs / f'{method}.log').open('w')
        processes.append((method, subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT), log))
    # Each evaluation the runs log is shown as it lands: the training takes minutes.
    shown = {method: 0 for method, _, _ in processes}
    while True:
        finished = all(process.poll() is not None for _, process, _ in processes)
        for method, _, _ in processes:
            rows = _evaluations(runs / method)
            for row in rows[shown[method] :]:
                print(
                    f'  {method}: step {int(row["step"]):,} of {steps:,}, '
                    f'evaluation return {float(row["eval_return_mean"]):.2f}',
                    flush=True,
                )
            shown[method] = len(rows)
        if finished:
            break
        time.sleep(1.0)
    for method, process, log in processes:
        log.close()
        if process.returncode != 0:
            msg = f'training {method} failed (exit {process.returncode}); see {runs / f"{method}.log"}'
            raise RuntimeError(msg)
        print(f'  {(runs / f"{method}.log").read_text().strip().splitlines()[-1]}', flush=True)


def _evaluations(run: Path) -> list[dict[str, str]]:
    """The complete rows of a run's evaluation.csv so far (none before it exists)."""
    path = run / 'evaluation.csv'
    if not path.exists():
        return []
    text = path.read_text()
    complete = text[: text.rfind('\n') + 1]  # a row being written is not read half
    return list(csv.DictReader(io.StringIO(complete)))


def _execute(
    checkpoints: dict[str, Path], bag: Path, episodes: int, log_dir: Path, domain: int | None
) -> dict[str, Any]:
    """Play each agent in its own arena (``/arena_liom``, ``/arena_nom``) at once, one recorder for both."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    arenas = [f'/arena_{name}' for name in checkpoints]
    with (
        ros_domain(domain) as (chosen_domain, chosen),
        ProcessGroup(log_dir=log_dir, env={**env, 'ROS_DOMAIN_ID': str(chosen_domain)}) as group,
    ):
        print(f'ROS domain {chosen_domain} ({chosen})', flush=True)
        recorder = group.start(
            'recorder',
            node_command(
                'liom_trainer',
                'recorder_node',
                ros_arguments(None, {'bag_dir': bag.parent, 'name': bag.name, 'arenas': arenas}),
            ),
        )
        deadline = time.monotonic() + 60
        while 'recording' not in recorder.output():
            if time.monotonic() > deadline or recorder.returncode() is not None:
                msg = f'the recorder did not start:\n{recorder.output()[-2000:]}'
                raise RuntimeError(msg)
            time.sleep(0.1)
        for name, checkpoint in checkpoints.items():
            arena = f'/arena_{name}'
            group.start(
                f'agent-{name}',
                node_command(
                    'liom_agent_node', 'agent_node', ros_arguments(arena, {'checkpoint': checkpoint})
                ),
            )
            parameters = {
                'copies': 10,
                'episodes': episodes,
                'seed': 7,
                'wait_for_readers': 2,  # the agent and the recorder
                'wait_for_privileged_readers': 1,  # the recorder
            }
            group.start(
                f'env-{name}', node_command('liom_env_node', 'env_node', ros_arguments(arena, parameters))
            )
        group.wait([f'env-{name}' for name in checkpoints], timeout_s=600)
        time.sleep(1.0)  # the last messages in flight
        group.stop()
        tags = {'env': 'LIOM_ENV', 'agent': 'LIOM_AGENT', 'recorder': 'LIOM_RECORDER'}
        summaries = {
            name: summary_line(process.output(), tags[name.split('-')[0]])
            for name, process in group.processes.items()
        }
    missing = [name for name, summary in summaries.items() if summary is None]
    if missing:
        msg = f'{missing} printed no summary; logs in {log_dir}'
        raise RuntimeError(msg)
    return summaries


def main(argv: Sequence[str] | None = None) -> int:
    """Run the main job; exit 0 when both agents played their episodes over ROS and the bags read back."""
    parser = argparse.ArgumentParser(prog='liom-main-job', description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=step_count, default=1_000_000, help='training steps of each agent')
    parser.add_argument('--episodes', type=int, default=200, help='episodes each agent plays over ROS')
    parser.add_argument('--runs', type=Path, default=Path('runs/main_job'), help='training runs go here')
    parser.add_argument('--bags', type=Path, default=Path('bags'), help='bags go here')
    parser.add_argument(
        '--domain',
        type=int,
        default=None,
        help="ROS domain id (default: the shell's ROS_DOMAIN_ID, else a free one)",
    )
    args = parser.parse_args(argv)
    try:
        _check_earlier_runs(args.runs, args.steps)
    except (ValueError, ArchiveError) as error:
        print(f'liom-main-job: error: {error}', file=sys.stderr)
        return 2
    args.runs.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    print(
        f'LIOM main job: train LIOM and NOM on speaker-listener ({args.steps:,} steps each, in-process)',
        flush=True,
    )
    _train(args.runs, args.steps)
    bag = args.bags / time.strftime('main_job_%Y%m%d_%H%M%S')
    print(
        'executing both through the ROS graph, each in its own arena (/arena_liom, /arena_nom): env node '
        f'(10 copies, the ten speakers, {args.episodes} episodes) + agent node (local topics only), '
        f'one recorder -> {bag}',
        flush=True,
    )
    checkpoints = {method: args.runs / method / 'agent.npz' for method in ('liom', 'nom')}
    summaries = _execute(checkpoints, bag, args.episodes, args.runs / 'ros_logs', args.domain)
    print()
    print('| agent | episodes over ROS | return (mean) | timeouts | dropped answers |')
    print('|---|---:|---:|---:|---:|')
    for method in checkpoints:
        env_summary = summaries[f'env-{method}']
        figures = [env_summary['episodes'], f'{env_summary["return_mean"]:.2f}', env_summary['timeouts']]
        figures.append(sum(env_summary['dropped'].values()))
        print(f'| {method} | ' + ' | '.join(str(f) for f in figures) + ' |')
    counts = message_counts(bag)
    print(f'bag {bag}: ' + json.dumps(dict(sorted(counts.items()))))
    print(f'main job finished in {time.monotonic() - started:.0f} s')
    ok = all(
        summaries[f'env-{m}']['episodes'] >= args.episodes and summaries[f'env-{m}']['timeouts'] == 0
        for m in checkpoints
    )
    print('RESULT: ' + ('PASS' if ok else 'FAIL'))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
