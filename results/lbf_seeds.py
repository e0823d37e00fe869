"""The foraging grid's seeds on 10,000 episodes each: LIOM, FIOM and NOM on the same episodes.

Usage: python results/lbf_seeds.py SEED [SEED ...]   (runs of results/paper_budget.sh, in
runs/paper_budget/level_based_foraging_full_sight/<method>/seed<k>)

Each run's last-40-evaluations level rests on 4,000 episodes played by a changing policy; this
plays each finished run's checkpoint on the same 10,000 episodes (initial states, opponents and
sampling from seed 0, as `liom evaluate --episodes 10000 --seed 0`), so that the methods of one
seed are compared episode by episode: LIOM - NOM and FIOM - NOM are paired differences, mean
+- 95% CI over the episodes. Also the opponent's own return beside each method and, for the
methods with an encoder, the held-out linear probe of the opponent id from mu(z) at steps 5 and
20 (`lbf_probe.py`, 4,000 episodes of seed 7). Prints one Markdown table, a row per seed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from lbf_probe import probe_run
from numpy.typing import NDArray

from liom_trainer.evaluate_runs import evaluate_run
from liom_trainer.statistics import format_mean

RUNS = Path('runs/paper_budget/level_based_foraging_full_sight')
EPISODES = 10_000
SEED = 0
METHODS = ('liom', 'fiom', 'nom')


def _probe(run: Path) -> str:
    probed = probe_run(run, [5, 20])
    return '' if probed is None else ' / '.join(f'{accuracy:.3f}' for _, accuracy in probed)


def main() -> None:
    """Evaluate every method of each seed given and print the table."""
    print(
        '| seed | LIOM | FIOM | NOM | LIOM - NOM (paired) | FIOM - NOM (paired) '
        "| opponent's return beside LIOM / FIOM / NOM | probe of the opponent id, step 5 / 20: LIOM; FIOM |"
    )
    print('|---:|---:|---:|---:|---:|---:|---|---|')
    for seed in (int(a) for a in sys.argv[1:]):
        own: dict[str, NDArray[np.float64]] = {}
        theirs: dict[str, float] = {}
        probes: dict[str, str] = {}
        for name in METHODS:
            run = RUNS / name / f'seed{seed}'
            (played,) = evaluate_run(run, EPISODES, SEED)
            own[name] = played.result.returns.astype(np.float64)
            theirs[name] = float(played.result.opponent_returns.mean())
            # Only a method with an encoder has an embedding to probe (NOM has none).
            probes[name] = '' if played.result.embeddings is None else _probe(run)
        print(
            f'| {seed} | {own["liom"].mean():.4f} | {own["fiom"].mean():.4f} | {own["nom"].mean():.4f} '
            f'| {format_mean(own["liom"] - own["nom"])} | {format_mean(own["fiom"] - own["nom"])} '
            f'| {theirs["liom"]:.3f} / {theirs["fiom"]:.3f} / {theirs["nom"]:.3f} '
            f'| {probes["liom"]}; {probes["fiom"]} |',
            flush=True,
        )


if __name__ == '__main__':
    main()
