"""How well a run's embedding mean mu(z_t) names the opponent: a held-out probe.

Usage: python results/lbf_probe.py RUN [STEP ...] [--probe linear|mlp ...] [--episodes N]
(default steps 5 and 20, the linear probe, 4,000 episodes)

Plays N evaluation episodes of RUN's checkpoint (seed 7), takes mu(z) at step t of each
episode, and fits a softmax regression from it to the opponent id on 70% of the episodes; prints
the accuracy on the other 30%. With ``--probe mlp`` the probe has one hidden layer: what mu(z)
holds in a form a linear read misses (it needs more episodes to fit: give tens of thousands).
Chance is 1/10. In full-view foraging H2 and H4 act alike, so about
0.9 is the most a perfect encoder can reach there. In speaker-listener an episode shows one
colour's message, and each colour's message is shared by groups of the ten maps, so the most
there is 0.5. The analyses issue makes this a command; this script is the lead that motivated
it (results/ablations/lbf_identity.md).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from liom_trainer.evaluate_runs import evaluate_run
from liom_trainer.evaluation import EvaluationEmbeddings

EPISODES = 4000
SEED = 7
Features = NDArray[np.float32]
Identity = NDArray[np.int64]


def probe_accuracy(
    embeddings: EvaluationEmbeddings, step: int, probe: Callable[[Features, Identity], float]
) -> tuple[int, float]:
    """Fit ``probe`` on mu(z) at ``step`` of each episode: (episodes, held-out accuracy).

    Its initial weights come from torch's global generator: seed it once before a series.
    """
    at = embeddings.step == step
    return int(at.sum()), probe(embeddings.mean[at], embeddings.opponent_id[at])


def linear_probe(features: Features, identity: Identity) -> float:
    """Held-out accuracy of a softmax regression from ``features`` (standardised) to the opponent id.

    Fit on the first 70% of the rows, scored on the rest; initial weights from torch's global
    generator.
    """
    return held_out_probe(features, identity, nn.Linear(features.shape[1], 10), 0.05, 500)


def mlp_probe(features: Features, identity: Identity) -> float:
    """:func:`linear_probe` with a hidden layer (128, ReLU): what mu(z) holds non-linearly."""
    probe = nn.Sequential(nn.Linear(features.shape[1], 128), nn.ReLU(), nn.Linear(128, 10))
    return held_out_probe(features, identity, probe, 1e-3, 2000)


def held_out_probe(
    features: Features,
    identity: Identity,
    probe: nn.Module,
    learning_rate: float,
    iterations: int,
) -> float:
    """Fit ``probe`` (features -> 10 logits) full-batch on the first 70% of the standardised rows.

    Returns its accuracy on the other 30%.
    """
    x = torch.tensor(features)
    x = (x - x.mean(0)) / (x.std(0) + 1e-6)
    y = torch.tensor(identity)
    fit = torch.arange(len(y)) < int(0.7 * len(y))
    optimiser = torch.optim.Adam(probe.parameters(), lr=learning_rate)
    for _ in range(iterations):
        optimiser.zero_grad()
        torch.nn.functional.cross_entropy(probe(x[fit]), y[fit]).backward()
        optimiser.step()
    with torch.no_grad():
        accuracy: float = (probe(x[~fit]).argmax(1) == y[~fit]).float().mean().item()
    return accuracy


PROBES = {'linear': linear_probe, 'mlp': mlp_probe}


def probe_run(
    run: Path, steps: list[int], probes: tuple[str, ...] = ('linear',), episodes: int = EPISODES
) -> list[tuple[int, float]] | None:
    """Play RUN's checkpoint once on the probe's episodes; probe mu(z) with each probe at each step.

    Returns (episodes, held-out accuracy) per probe and step, probe-major, in the order given;
    ``None`` for a method without an encoder.
    """
    (played,) = evaluate_run(run, episodes, SEED)
    if played.result.embeddings is None:
        return None
    probed = []
    for probe in probes:
        torch.manual_seed(SEED)
        probed += [probe_accuracy(played.result.embeddings, step, PROBES[probe]) for step in steps]
    return probed


def main() -> None:
    """Print each probe's held-out accuracy at each step asked for."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('run', type=Path, help='a run directory with checkpoint.npz')
    parser.add_argument('steps', type=int, nargs='*', default=[5, 20], help='episode steps to probe')
    parser.add_argument(
        '--probe', choices=tuple(PROBES), nargs='+', default=['linear'], help='how mu(z) is read'
    )
    parser.add_argument('--episodes', type=int, default=EPISODES, help='episodes to play')
    args = parser.parse_args()
    torch.set_num_threads(1)
    probed = probe_run(args.run, args.steps, tuple(args.probe), args.episodes)
    if probed is None:
        raise SystemExit(f'{args.run}: its method has no encoder to probe')
    asked = [(probe, step) for probe in args.probe for step in args.steps]
    for (probe, step), (episodes, accuracy) in zip(asked, probed, strict=True):
        print(
            f'{args.run} step {step}: {episodes} episodes, {probe} probe, '
            f'held-out accuracy of the opponent id {accuracy:.3f}'
        )


if __name__ == '__main__':
    main()
