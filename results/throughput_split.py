"""Where LIOM's training time goes: collecting a chunk against updating on it.

Usage: python results/throughput_split.py [ENV]   (default speaker_listener_mpe)

Trains in this process with `liom benchmark`'s measurement
(liom_trainer.benchmark.measure_training, 4 s per configuration after its warm-up), which times
`collect()` and `update()` separately: LIOM at the default preset, LIOM without the VAE replay,
and NOM, each twice, alternating, so that the ratios come from one window.
"""

from __future__ import annotations

import sys
from typing import Any

from liom_trainer.benchmark import measure_training

SECONDS = 4.0
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    'LIOM, default preset': ('liom', {}),
    'LIOM, vae_replay 0': ('liom', {'vae_replay': 0}),
    'NOM': ('nom', {}),
}


def main() -> None:
    """Print one line per measurement: steps/s, and collect and update ms per 50 steps."""
    env = sys.argv[1] if len(sys.argv) > 1 else 'speaker_listener_mpe'
    for _ in range(2):
        for name, (method, overrides) in VARIANTS.items():
            t = measure_training(env, method, batched=True, seconds=SECONDS, overrides=overrides)
            steps = t.steps_per_second * (t.collect_seconds + t.update_seconds)
            per = 1e3 * 50 / steps
            print(
                f'{name}: {t.steps_per_second:,.0f} steps/s, collect {t.collect_seconds * per:.2f} ms, '
                f'update {t.update_seconds * per:.2f} ms per 50 steps'
            )


if __name__ == '__main__':
    main()
