"""Copy a run's training checkpoint into a new run directory with some configuration fields changed.

Usage: python fork_checkpoint.py SOURCE_RUN NEW_RUN '{"field": value, ...}'

Then `liom train ... --run-dir NEW_RUN` with the same changed flags resumes the source run's exact
state (weights, optimiser, counters) under the new settings: what a change does from one state.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from liom_msgs_py.archive import read_archive, write_archive
from liom_trainer.checkpoint import TRAINING_CHECKPOINT


def main(source: Path, target: Path, changes: dict[str, object]) -> None:
    """Write ``target`` as ``source`` with ``changes`` applied to its stored configuration."""
    target.mkdir(parents=True, exist_ok=False)
    arrays, metadata = read_archive(source / 'checkpoint.npz', TRAINING_CHECKPOINT)
    metadata['config'] = {**metadata['config'], **changes}
    write_archive(target / 'checkpoint.npz', TRAINING_CHECKPOINT, arrays, metadata)
    shutil.copy(source / 'evaluation.csv', target / 'evaluation.csv')
    config = {**json.loads((source / 'config.json').read_text()), **changes}
    (target / 'config.json').write_text(json.dumps(config, indent=2, sort_keys=True))


if __name__ == '__main__':
    main(Path(sys.argv[1]), Path(sys.argv[2]), json.loads(sys.argv[3]))
