"""Benchmark: environment steps/s of the PettingZoo reference vs the batched implementation.

Each measurement steps an :class:`~liom_env_node.arena.Arena` — the environment copies with the
environment's available opponents acting on their own observations — with uniformly random
controlled-agent actions for a fixed wall-clock budget, and counts copies * steps per second. The
PettingZoo and batched figures of a row are measured in the same run, one after the other.

Run ``liom-env-benchmark`` (``--help`` for options); the table it prints is in the package README.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from liom_env_node.arena import Arena
from liom_env_node.environments import BUILTIN_ENVIRONMENTS, EnvironmentSpec, load_environment
from liom_env_node.pettingzoo_vector import make_vector_env

__all__ = ['Measurement', 'main', 'measure_steps_per_second']


@dataclass(frozen=True)
class Measurement:
    """Throughput of one environment path at one number of copies."""

    environment: str
    """Environment name."""
    copies: int
    """Copies stepped together."""
    pettingzoo: float
    """Environment steps/s (copies * steps / s) through the PettingZoo reference."""
    batched: float | None
    """Environment steps/s through the batched implementation; None if the environment has none."""

    @property
    def ratio(self) -> float | None:
        """How many times faster the batched path is."""
        return None if self.batched is None else self.batched / self.pettingzoo


def measure_steps_per_second(
    spec: EnvironmentSpec, copies: int, batched: bool, seconds: float, seed: int = 0
) -> float:
    """Step an arena of ``copies`` copies for about ``seconds`` and return environment steps/s.

    Args:
        spec: Environment to measure.
        copies: Number of copies stepped together.
        batched: Use the batched implementation (else the PettingZoo reference).
        seconds: Wall-clock budget of the timed part (a short warm-up precedes it).
        seed: Seed of environment, opponents and random actions.
    """
    env = make_vector_env(spec, copies, seed, batched=batched)
    arena = Arena(env, spec.make_opponents(), seed=seed)
    arena.reset(seed=seed)
    sizes = np.asarray(env.spaces.controlled_action_sizes)
    rng = np.random.default_rng(seed)
    # Actions are drawn ahead so the timed loop measures the environment and its opponents only.
    actions = rng.integers(sizes, size=(256, copies, sizes.shape[0]))
    for k in range(16):
        arena.step(actions[k])
    steps = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        for k in range(32):
            arena.step(actions[(steps + k) % actions.shape[0]])
        steps += 32
        now = time.perf_counter()
        if now >= deadline:
            return copies * steps / (now - start)


def _format_table(rows: Sequence[Measurement]) -> str:
    lines = [
        '| environment | copies | PettingZoo steps/s | batched steps/s | batched / PettingZoo |',
        '|---|---:|---:|---:|---:|',
    ]
    for row in rows:
        batched = '-' if row.batched is None else f'{row.batched:,.0f}'
        ratio = '-' if row.ratio is None else f'{row.ratio:.1f}x'
        lines.append(f'| {row.environment} | {row.copies} | {row.pettingzoo:,.0f} | {batched} | {ratio} |')
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Measure every requested environment at every requested number of copies and print the table."""
    parser = argparse.ArgumentParser(prog='liom-env-benchmark', description=__doc__.split('\n\n')[0])
    parser.add_argument(
        '--env',
        nargs='+',
        default=list(BUILTIN_ENVIRONMENTS),
        help='environments (built-in names or module:attr)',
    )
    parser.add_argument('--copies', nargs='+', type=int, default=[1, 10, 64], help='numbers of copies')
    parser.add_argument('--seconds', type=float, default=1.0, help='timed budget per measurement')
    parser.add_argument('--target', type=float, default=20.0, help='ratio the largest copy count must reach')
    args = parser.parse_args(argv)
    rows = []
    for name in args.env:
        spec = load_environment(name)
        for copies in args.copies:
            pettingzoo = measure_steps_per_second(spec, copies, batched=False, seconds=args.seconds)
            batched = (
                None
                if spec.make_batched is None
                else measure_steps_per_second(spec, copies, batched=True, seconds=args.seconds)
            )
            rows.append(Measurement(spec.name, copies, pettingzoo, batched))
    machine = platform.processor() or platform.machine()
    print(f'# {machine}, Python {platform.python_version()}, NumPy {np.__version__}, {args.seconds:g} s each')
    print(_format_table(rows))
    largest = max(args.copies)
    missed = [
        row for row in rows if row.copies == largest and row.ratio is not None and row.ratio < args.target
    ]
    for row in missed:
        ratio = row.ratio or 0.0
        print(f'below target: {row.environment} at {largest} copies is {ratio:.1f}x < {args.target:.0f}x')
    print('target met' if not missed else 'target missed')
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
