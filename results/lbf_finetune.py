"""Prepare results/ablations/lbf_finetune.grid: a trained NOM run continued against one opponent.

Usage: python results/lbf_finetune.py [GENERALIST_RUN [GRID_NAME]]
(defaults runs/ablations/lbf_full_sight/nom/seed0 and lbf_finetune: the runs go to
runs/ablations/GRID_NAME/, for results/ablations/GRID_NAME.grid)

NOM trained from scratch against a single foraging opponent (lbf_specialists.grid) is no fair
best response: against H3, which loads the foods it can reach first, it never learns to forage.
So each run here starts from the generalist (NOM trained against all ten opponents) and goes on
training against opponent k alone; the variant ``all`` goes on against all ten, the control for
the extra steps. This writes each run's directory under runs/ablations/lbf_finetune/ as a copy
of the generalist's whose stored configuration names the new opponent set, so that
`SEEDS=0 STEPS=4000000 bash results/ablations.sh results/ablations/lbf_finetune.grid` resumes
every one of them from the generalist's step. Runs already prepared are left alone.
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import replace
from pathlib import Path

from liom_msgs_py.archive import read_archive, write_archive
from liom_trainer.checkpoint import TRAINING_CHECKPOINT
from liom_trainer.config import TrainConfig

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = {'all': (), **{f'opp{k}': (k,) for k in range(10)}}


def main() -> None:
    """Write every variant's starting run directory."""
    generalist = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / 'runs/ablations/lbf_full_sight/nom/seed0'
    name = sys.argv[2] if len(sys.argv) > 2 else 'lbf_finetune'
    arrays, metadata = read_archive(generalist / 'checkpoint.npz', TRAINING_CHECKPOINT)
    config = TrainConfig.from_json(metadata['config'])
    for variant, opponents in VARIANTS.items():
        run = ROOT / 'runs/ablations' / name / variant / f'seed{config.seed}'
        if (run / 'checkpoint.npz').exists():
            continue
        run.mkdir(parents=True)
        changed = replace(config, opponent_ids=opponents)
        shutil.copy(generalist / 'evaluation.csv', run / 'evaluation.csv')
        (run / 'config.json').write_text(changed.dumps() + '\n')
        write_archive(
            run / 'checkpoint.npz', TRAINING_CHECKPOINT, arrays, {**metadata, 'config': changed.to_json()}
        )
        print(f'{run}: from {generalist} at its step, opponents {list(opponents) or "all"}')


if __name__ == '__main__':
    main()
