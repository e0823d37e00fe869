"""What knowing the foraging opponent is worth, per seed: specialists against their control.

Usage: python results/lbf_headroom.py SEED [SEED ...]   (runs of results/ablations/lbf_finetune_best.grid,
in runs/ablations/lbf_finetune_best/<variant>/seed<k>)

For one seed, the grid's NOM at 10M steps went on 1M steps against opponent k alone (``opp<k>``,
a specialist: the most a policy that knew its opponent could gain by playing one policy per
opponent) and 1M steps against all ten (``all``, the control for the extra steps). This plays the
control on 10,000 episodes and each specialist on 1,000 against its own opponent (initial states
and sampling from seed 0, as `liom evaluate --per-opponent`), and prints, per opponent and seed,
the specialist's return minus the control's against that opponent; the last row is the mean over
the ten opponents (each weighted alike), the headroom a model of the opponent could take. The
column "over the seeds" is mean +- 95% CI (Student t) over the seeds given.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from liom_trainer.evaluate_runs import evaluate_run
from liom_trainer.statistics import format_mean

RUNS = Path('runs/ablations/lbf_finetune_best')
OPPONENTS = 10
CONTROL_EPISODES = 10_000
SPECIALIST_EPISODES = 1_000
SEED = 0


def headroom(seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per opponent: (specialist - control return, the opponent's own return beside the specialist)."""
    (control,) = evaluate_run(RUNS / 'all' / f'seed{seed}', CONTROL_EPISODES, SEED)
    gain = np.zeros(OPPONENTS)
    theirs = np.zeros(OPPONENTS)
    for opponent in range(OPPONENTS):
        (specialist,) = evaluate_run(RUNS / f'opp{opponent}' / f'seed{seed}', SPECIALIST_EPISODES, SEED)
        played = np.unique(specialist.result.opponent_ids)
        if played.tolist() != [opponent]:
            msg = f'{specialist.run} played opponents {played}, not {opponent} alone'
            raise SystemExit(msg)
        against = control.result.opponent_ids == opponent
        gain[opponent] = specialist.result.returns.mean() - control.result.returns[against].mean()
        theirs[opponent] = specialist.result.opponent_returns.mean()
    return gain, theirs


def main() -> None:
    """Evaluate each seed's control and specialists and print the table."""
    seeds = [int(a) for a in sys.argv[1:]]
    if not seeds:
        raise SystemExit(__doc__)
    gains, theirs = zip(*(headroom(seed) for seed in seeds), strict=True)
    gain = np.stack(gains, 1)  # (opponent, seed)
    print(
        '| opponent | '
        + ' | '.join(f'seed {s}' for s in seeds)
        + ' | over the seeds | opponent beside the specialist |'
    )
    print('|---:|' + '---:|' * (len(seeds) + 2))
    for opponent in range(OPPONENTS):
        cells = ' | '.join(f'{g:+.3f}' for g in gain[opponent])
        beside = np.mean([t[opponent] for t in theirs])
        print(f'| {opponent} | {cells} | {format_mean(gain[opponent])} | {beside:.3f} |')
    mean = gain.mean(0)
    cells = ' | '.join(f'{g:+.4f}' for g in mean)
    print(f'| mean of the ten | {cells} | {format_mean(mean)} | {np.mean(theirs):.3f} |')


if __name__ == '__main__':
    main()
