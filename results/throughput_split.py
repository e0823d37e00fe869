"""Where LIOM's training time goes: collecting a chunk against updating on it, per replayed chunk.

Usage: python results/throughput_split.py [ENV]   (default speaker_listener_mpe)

Trains in this process with `liom benchmark`'s measurement
(liom_trainer.benchmark.measure_training, 4 s per configuration after its warm-up), which times
`collect()` and `update()` separately: the paper preset, LIOM at the default preset with 0 to 3
replayed chunks per VAE batch, and NOM, each twice, alternating, so that the ratios come from one
window. The last line gives what one replayed chunk adds to the update per environment step.
"""

from __future__ import annotations

import sys
from typing import Any

from liom_trainer.benchmark import measure_training

SECONDS = 4.0
REPLAYS = range(4)
"""Replayed chunks per VAE batch measured at the default preset."""
VARIANTS: dict[str, tuple[str, str, dict[str, Any]]] = {
    'LIOM, paper preset': ('liom', 'paper', {}),
    **{f'LIOM, vae_replay {n}': ('liom', 'default', {'vae_replay': n}) for n in REPLAYS},
    'NOM': ('nom', 'default', {}),
}


def main() -> None:
    """Print one line per measurement: steps/s, and collect and update ms per 50 steps."""
    env = sys.argv[1] if len(sys.argv) > 1 else 'speaker_listener_mpe'
    update_us: dict[int, list[float]] = {n: [] for n in REPLAYS}
    for _ in range(2):
        for name, (method, preset, overrides) in VARIANTS.items():
            t = measure_training(env, method, True, SECONDS, overrides=overrides, preset=preset)
            steps = t.steps_per_second * (t.collect_seconds + t.update_seconds)
            per = 1e3 * 50 / steps
            print(
                f'{name}: {t.steps_per_second:,.0f} steps/s, collect {t.collect_seconds * per:.2f} ms, '
                f'update {t.update_seconds * per:.2f} ms per 50 steps',
                flush=True,
            )
            if 'vae_replay' in overrides:
                update_us[overrides['vae_replay']].append(1e6 * t.update_seconds / steps)
    means = [sum(update_us[n]) / len(update_us[n]) for n in REPLAYS]
    per_chunk = (means[-1] - means[0]) / REPLAYS[-1]
    print(
        f'update per environment step: {", ".join(f"{m:.1f}" for m in means)} us with '
        f'0-{REPLAYS[-1]} replayed chunks; each chunk adds {per_chunk:.1f} us '
        f'({per_chunk / means[0]:.2f} of the update without replay)'
    )


if __name__ == '__main__':
    main()
