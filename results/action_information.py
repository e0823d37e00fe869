"""How much knowing the opponent tells about its next action, beyond its own observation.

Usage: python results/action_information.py [ENV ...]
(default: level_based_foraging_full_sight speaker_listener_mpe)

The decoder's action term (eq. 9) is -log p(a_-1 | o_-1, z). It rewards an encoder for naming the
opponent only by how much better the opponent's action is predicted from (o_-1, opponent id) than
from o_-1 alone: I(a_-1; id | o_-1). This script estimates that information directly. It plays
STEPS environment steps of each environment (10 copies, seed 0; the controlled agent acts
uniformly at random, the opponents are the environment's ten, drawn per episode), then fits two
classifiers of the decoder's shape (two hidden ReLU layers of 128) on 70% of the episodes:
a_-1 from o_-1, and a_-1 from [o_-1, one-hot id]; it prints their cross-entropy on the other 30%
(nats per step) and the difference. A third fit from the id alone shows how much the observation
adds. The lead it tests: results/ablations/lbf_identity.md ("Does FIOM's encoder know the
opponent?").
"""

from __future__ import annotations

import sys
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from liom_env_node.arena import Arena
from liom_env_node.environments import load_environment
from liom_env_node.pettingzoo_vector import make_vector_env

STEPS = 200_000
COPIES = 10
SEED = 0
EPOCHS = 40
BATCH = 1024


class Played(NamedTuple):
    """Every step of :func:`play`, and the sizes the environment declares (not what the data shows)."""

    observation: np.ndarray
    action: np.ndarray
    opponent_id: np.ndarray
    episode: np.ndarray
    action_sizes: tuple[int, ...]
    opponents: int


def play(env_name: str) -> Played:
    """(o_-1, a_-1, opponent id, episode key) of every step, beside a uniformly random agent."""
    spec = load_environment(env_name)
    spaces = spec.spaces()
    sizes = spaces.controlled_action_sizes
    opponents = spec.make_opponents()
    arena = Arena(make_vector_env(spec, COPIES, SEED, batched=True), opponents, None, SEED)
    rng = np.random.default_rng(SEED)
    observed = arena.reset(SEED).opponent_observation
    observations, actions, ids, episodes = [], [], [], []
    for _ in range(STEPS // COPIES):
        action = np.stack([rng.integers(size, size=COPIES) for size in sizes], axis=1)
        step = arena.step(action)
        observations.append(observed)
        actions.append(step.opponent_action.copy())
        ids.append(step.opponent_id)
        episodes.append(step.episode * COPIES + np.arange(COPIES))
        observed = step.result.opponent_observation  # the next step's, after any auto-reset
    return Played(
        np.concatenate(observations).astype(np.float32),
        np.concatenate(actions),
        np.concatenate(ids),
        np.concatenate(episodes),
        tuple(spaces.opponent_action_sizes),
        len(opponents),
    )


def held_out_cross_entropy(
    x: np.ndarray, action: np.ndarray, sizes: tuple[int, ...], fit: np.ndarray
) -> float:
    """Cross-entropy (nats, summed over action components) of a classifier fitted on ``fit``."""
    torch.manual_seed(SEED)
    inputs = torch.tensor(x)
    mean, std = inputs[fit].mean(0), inputs[fit].std(0) + 1e-6
    inputs = (inputs - mean) / std
    targets = torch.tensor(action)
    net = nn.Sequential(
        nn.Linear(x.shape[1], 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, sum(sizes))
    )
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    rows = np.flatnonzero(fit)

    def loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        parts = logits.split(sizes, dim=1)
        return sum(  # type: ignore[return-value]
            nn.functional.cross_entropy(part, target[:, k]) for k, part in enumerate(parts)
        )

    generator = np.random.default_rng(SEED)
    for _ in range(EPOCHS):
        generator.shuffle(rows)
        for start in range(0, len(rows), BATCH):
            batch = torch.from_numpy(rows[start : start + BATCH])
            optimiser.zero_grad()
            loss(net(inputs[batch]), targets[batch]).backward()
            optimiser.step()
    with torch.no_grad():
        held = torch.from_numpy(np.flatnonzero(~fit))
        return float(loss(net(inputs[held]), targets[held]))


def main() -> None:
    """Print, per environment, the held-out cross-entropy of each classifier and the difference."""
    torch.set_num_threads(1)
    for env_name in sys.argv[1:] or ['level_based_foraging_full_sight', 'speaker_listener_mpe']:
        played = play(env_name)
        observation, action, sizes = played.observation, played.action, played.action_sizes
        fit = (played.episode * 2654435761 % 10) < 7  # 70% of the episodes, whole episodes apart
        one_hot = np.eye(played.opponents, dtype=np.float32)[played.opponent_id]
        from_observation = held_out_cross_entropy(observation, action, sizes, fit)
        both = np.concatenate([observation, one_hot], axis=1)
        from_both = held_out_cross_entropy(both, action, sizes, fit)
        from_id = held_out_cross_entropy(one_hot, action, sizes, fit)
        print(
            f'{env_name}: {len(played.opponent_id):,} steps; held-out cross-entropy of a_-1 (nats): '
            f'from o_-1 {from_observation:.3f}, from [o_-1, id] {from_both:.3f}, from id {from_id:.3f}; '
            f'I(a_-1; id | o_-1) ~ {from_observation - from_both:.3f}',
            flush=True,
        )


if __name__ == '__main__':
    main()
