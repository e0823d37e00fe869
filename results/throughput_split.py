"""Where LIOM's training time goes: collecting a chunk against updating on it.

Usage: python results/throughput_split.py [ENV]   (default speaker_listener_mpe)

Trains in this process, as `liom benchmark` does, for 4 s per configuration after 30 warm-up
updates, and times `collect()` and `update()` separately: LIOM at the default preset, LIOM without
the VAE replay, and NOM, each twice, alternating, so that the ratios come from one window.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

from liom_env_node.environments import load_environment
from liom_trainer.config import TrainConfig
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner, configure_compute

SECONDS = 4.0


def measure(config: TrainConfig) -> tuple[float, float, float]:
    """Steps/s, and collect and update milliseconds per 50 environment steps."""
    configure_compute(config)
    spec = load_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    arena = build_arena(config, spec, config.num_envs, 0)
    actor = ArenaActor(arena, learner.model, method(config.method), config.bootstrap_truncated)
    actor.reset(0)
    collector = RolloutCollector(actor, config.rollout_length)
    for _ in range(30):
        learner.update(collector.collect())
    collecting = updating = 0.0
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < SECONDS:
        a = time.perf_counter()
        chunk = collector.collect()
        b = time.perf_counter()
        learner.update(chunk)
        collecting += b - a
        updating += time.perf_counter() - b
        steps += chunk.action.shape[0] * chunk.action.shape[1]
    per = 1e3 * 50 / steps
    return steps / (collecting + updating), collecting * per, updating * per


def main() -> None:
    """Print one line per measurement."""
    base = TrainConfig(env=sys.argv[1] if len(sys.argv) > 1 else 'speaker_listener_mpe', method='liom')
    variants = {
        'LIOM, default preset': base,
        'LIOM, vae_replay 0': replace(base, vae_replay=0),
        'NOM': replace(base, method='nom'),
    }
    for _ in range(2):
        for name, config in variants.items():
            rate, collect, update = measure(config)
            print(
                f'{name}: {rate:,.0f} steps/s, collect {collect:.2f} ms, update {update:.2f} ms per 50 steps'
            )


if __name__ == '__main__':
    main()
