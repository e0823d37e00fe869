"""``liom benchmark``: training throughput of the in-process trainer, updates included.

Each measurement trains one method on one environment (10 copies by default, one torch thread,
a preset's configuration otherwise: ``--preset``, the default preset unless given) for a fixed
wall-clock budget after a warm-up, and reports environment steps/s (copies * steps / s, acting
and updates together) and the process's peak resident memory. Every measurement runs in its own
process (forked from a server that has done the imports), so peak memory is that run's alone.
The same trainer fed by the PettingZoo reference environments is measured in the same run, for
the batched / PettingZoo ratio, and ``--reference PRESET`` measures each batched row again at
another preset right after it, for the ratio of the two presets' speeds: speed varies too much
from one day to the next on a shared machine for rows of different runs to be compared.
"""

from __future__ import annotations

import argparse
import multiprocessing
import platform
import resource
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import torch

from liom_env_node.environments import BUILTIN_ENVIRONMENTS, load_environment
from liom_trainer.config import PRESETS, TrainConfig
from liom_trainer.learner import Learner
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner, configure_compute

__all__ = ['TARGETS', 'Throughput', 'add_parser', 'measure_training', 'missed_targets', 'training_parts']

TARGETS = {'speaker_listener': 12_000.0, 'double_speaker_listener': 12_000.0, 'level_based_foraging': 8_000.0}
"""LIOM steps/s each built-in environment should reach on the 2-core development machine."""


@dataclass(frozen=True)
class Throughput:
    """One measured training configuration."""

    environment: str
    method: str
    batched: bool
    steps_per_second: float
    peak_memory_mib: float
    collect_seconds: float
    """Of the timed budget, the time spent acting (collecting chunks)."""
    update_seconds: float
    """Of the timed budget, the time spent in updates."""
    preset: str
    """The preset whose configuration was measured."""


def training_parts(
    env: str,
    method_name: str,
    batched: bool,
    copies: int = 10,
    overrides: Mapping[str, Any] | None = None,
    preset: str = 'default',
) -> tuple[Learner, RolloutCollector]:
    """The learner and collector :func:`measure_training` times, after its 10 warm-up updates.

    The configuration is ``preset``'s for ``env``; ``overrides`` replaces fields of it (for
    example ``vae_replay``).
    """
    config = TrainConfig.from_preset(
        preset, env=env, method=method_name, num_envs=copies, batched=batched, **(overrides or {})
    )
    configure_compute(config)
    spec = load_environment(env)
    learner = build_learner(config, spec, spec.spaces())
    arena = build_arena(config, spec, copies, 0)
    actor = ArenaActor(arena, learner.model, method(method_name), config.bootstrap_truncated)
    actor.reset(0, stagger=config.stagger_steps)
    collector = RolloutCollector(actor, config.rollout_length)
    for _ in range(10):
        learner.update(collector.collect())
    return learner, collector


def measure_training(
    env: str,
    method_name: str,
    batched: bool,
    seconds: float,
    copies: int = 10,
    overrides: Mapping[str, Any] | None = None,
    preset: str = 'default',
) -> Throughput:
    """Train for about ``seconds`` (after a warm-up) in this process and measure it.

    The configuration is ``preset``'s; ``overrides`` replaces fields of it (for example
    ``vae_replay``).
    """
    learner, collector = training_parts(env, method_name, batched, copies, overrides, preset)
    spec_name = load_environment(env).name
    steps = 0
    collecting = updating = 0.0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        began = time.perf_counter()
        chunk = collector.collect()
        collected = time.perf_counter()
        learner.update(chunk)
        collecting += collected - began
        updating += time.perf_counter() - collected
        steps += chunk.action.shape[0] * chunk.action.shape[1]
    rate = steps / (time.perf_counter() - start)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    return Throughput(spec_name, method_name, batched, rate, peak, collecting, updating, preset)


def missed_targets(
    rows: Sequence[Throughput], preset: str, targets: Mapping[str, float] = TARGETS
) -> list[str] | None:
    """A line naming each batched LIOM row of ``preset`` below its environment's target, in order.

    None when no row has a target to be judged by (no LIOM row, or only other environments).
    Rows of another preset (``--reference``) are not judged.
    """
    judged = [
        r
        for r in rows
        if r.method == 'liom' and r.batched and r.preset == preset and r.environment in targets
    ]
    if not judged:
        return None
    return [
        f'below target: {r.environment} LIOM at preset {preset} '
        f'{r.steps_per_second:,.0f} steps/s < {targets[r.environment]:,.0f}'
        for r in judged
        if r.steps_per_second < targets[r.environment]
    ]


def _row_processes() -> ProcessPoolExecutor:
    """A pool that runs each measurement in a new process, forked from one that has the imports.

    A new process per row keeps each row's peak memory its own; forking it from a server that
    has already imported torch and the trainer spares each row that import (about 5 s of CPU).
    """
    context = multiprocessing.get_context('forkserver')
    context.set_forkserver_preload(['liom_trainer.benchmark'])
    return ProcessPoolExecutor(max_workers=1, mp_context=context, max_tasks_per_child=1)


def _run(arguments: argparse.Namespace) -> int:
    for env in arguments.env:  # every name checked before the first row runs
        load_environment(env)
    for name in arguments.method:
        method(name)
    preset, reference = arguments.preset, arguments.reference
    if reference == preset:
        msg = f'--reference {reference} is the measured preset itself: name another one'
        raise ValueError(msg)
    plan: list[tuple[str, str, bool, str]] = []
    for env in arguments.env:
        for name in arguments.method:
            plan.append((env, name, True, preset))
            if reference is not None:
                plan.append((env, name, True, reference))
        if arguments.pettingzoo:
            plan.append((env, 'liom', False, preset))
    # Each row is printed as soon as it is measured: a long benchmark shows its progress.
    print(
        f'# {platform.processor() or platform.machine()}, torch {torch.__version__}, 1 torch thread, '
        f'{arguments.copies} copies, preset {preset}'
        + (f', reference preset {reference}' if reference is not None else '')
        + f', {arguments.seconds:g} s per row, each row its own process ({len(plan)} rows)',
        flush=True,
    )
    print('| environment | method | environments | preset | steps/s (updates included) | peak memory MiB |')
    print('|---|---|---|---|---:|---:|', flush=True)
    rows: list[Throughput] = []
    with _row_processes() as processes:
        for env, name, from_batched, row_preset in plan:
            measured = processes.submit(
                measure_training,
                env,
                name,
                from_batched,
                arguments.seconds,
                arguments.copies,
                preset=row_preset,
            )
            try:
                row = measured.result()
            except Exception as error:  # the row's own failure, or its process's death
                msg = f'measurement {env}/{name} at preset {row_preset} failed: {error!r}'
                raise RuntimeError(msg) from error
            rows.append(row)
            source = 'batched' if row.batched else 'PettingZoo'
            rate, memory = f'{row.steps_per_second:,.0f}', f'{row.peak_memory_mib:,.0f}'
            print(
                f'| {row.environment} | {row.method} | {source} | {row.preset} | {rate} | {memory} |',
                flush=True,
            )
    for env in arguments.env:
        spec_name = load_environment(env).name
        measured_here = [r for r in rows if r.environment == spec_name and r.preset == preset]
        batched = next((r for r in measured_here if r.batched and r.method == 'liom'), None)
        pettingzoo = next((r for r in measured_here if not r.batched), None)
        if batched is not None and pettingzoo is not None:
            ratio = batched.steps_per_second / pettingzoo.steps_per_second
            print(f'{spec_name}: LIOM batched / PettingZoo = {ratio:.1f}x')
        if reference is None:
            continue
        for row in (r for r in measured_here if r.batched):
            other = next(
                r
                for r in rows
                if r.environment == spec_name and r.method == row.method and r.preset == reference
            )
            ratio = row.steps_per_second / other.steps_per_second
            print(f'{spec_name}: {row.method.upper()} {preset} / {reference} = {ratio:.2f}x')
    missed = missed_targets(rows, preset)
    if missed is None:
        print('no LIOM row on an environment with a target')
        return 0
    for line in missed:
        print(line)
    # --no-target still reports the comparison; it only keeps a miss from failing the command.
    print('targets met' if not missed else 'targets missed')
    return 1 if missed and arguments.target else 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom benchmark``."""
    parser = commands.add_parser(
        'benchmark', help='training throughput (steps/s, updates included) and peak memory'
    )
    parser.add_argument('--env', nargs='+', default=list(BUILTIN_ENVIRONMENTS), help='environments')
    parser.add_argument('--method', nargs='+', default=['liom', 'fiom', 'nom'], help='methods')
    parser.add_argument('--seconds', type=float, default=10.0, help='timed budget per row')
    parser.add_argument('--copies', type=int, default=10, help='parallel environment copies')
    parser.add_argument(
        '--preset', choices=PRESETS, default='default', help='the configuration measured (targets: default)'
    )
    parser.add_argument(
        '--reference',
        choices=PRESETS,
        default=None,
        help='measure each batched row again at this preset, right after it, and print the ratio',
    )
    parser.add_argument(
        '--pettingzoo',
        action=argparse.BooleanOptionalAction,
        default=True,
        help='also measure LIOM on PettingZoo',
    )
    parser.add_argument(
        '--target',
        action=argparse.BooleanOptionalAction,
        default=True,
        help='exit 1 below the LIOM targets (off: report them, exit 0)',
    )
    parser.set_defaults(run=_run)
