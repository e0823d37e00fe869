"""Two trained runs on the same episodes: each one's return and their paired difference.

Usage: python results/lbf_paired.py RUN_A RUN_B [RUN_A RUN_B ...] [--episodes N] [--per-opponent]

Each pair's checkpoints are played on the same N episodes (default 10,000; initial states,
opponents and sampling from seed 0, as `liom evaluate --episodes N --seed 0`), and A - B is taken
episode by episode: mean +- 95% CI over the episodes. One Markdown row per pair. The runs may be
of any environment and method, as long as a pair shares its environment and opponents. With
``--per-opponent`` a second table splits each pair's difference by the opponent of the episodes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from liom_trainer.evaluate_runs import evaluate_run
from liom_trainer.statistics import format_mean

SEED = 0


def main() -> None:
    """Evaluate each pair and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('runs', type=Path, nargs='+', help='run directories, in pairs A B')
    parser.add_argument('--episodes', type=int, default=10_000, help='episodes each run plays')
    parser.add_argument('--per-opponent', action='store_true', help='also A - B per opponent')
    args = parser.parse_args()
    if len(args.runs) % 2:
        parser.error(f'runs come in pairs A B; got {len(args.runs)} runs')
    print('| A | B | A | B | A - B (paired) |')
    print('|---|---|---:|---:|---:|')
    split: list[str] = []
    for a, b in zip(args.runs[::2], args.runs[1::2], strict=True):
        (played_a,) = evaluate_run(a, args.episodes, SEED)
        (played_b,) = evaluate_run(b, args.episodes, SEED)
        if played_a.env != played_b.env:
            parser.error(
                f'{a} plays {played_a.env!r} and {b} {played_b.env!r}: a pair shares its environment'
            )
        returns_a = played_a.result.returns.astype(np.float64)
        returns_b = played_b.result.returns.astype(np.float64)
        difference = returns_a - returns_b
        paired = format_mean(difference)
        print(f'| {a} | {b} | {returns_a.mean():.4f} | {returns_b.mean():.4f} | {paired} |', flush=True)
        opponents = played_a.result.opponent_ids
        if not np.array_equal(opponents, played_b.result.opponent_ids):
            parser.error(f'{a} and {b} met other opponents in the same episodes: not a pair')
        for opponent in np.unique(opponents):
            against = difference[opponents == opponent]
            split.append(f'| {a} | {b} | {opponent} | {len(against):,} | {format_mean(against)} |')
    if args.per_opponent:
        print('\n| A | B | opponent | episodes | A - B (paired) |\n|---|---|---:|---:|---:|')
        print('\n'.join(split))


if __name__ == '__main__':
    main()
