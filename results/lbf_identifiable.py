"""How much of who the opponent is can any encoder of LIOM's shape learn from 20 foraging steps?

Usage: python results/lbf_identifiable.py RUN [EPISODES]   (default 10,000 episodes)

The VAE's encoders name the opponent 18-20% of the time at step 20 (`lbf_probe.py`, chance 10%).
That is either all that 20 steps reveal, or the VAE's objective does not ask for more. This
separates the two: RUN's checkpoint plays EPISODES episodes (initial states, opponents and
sampling from seed 11, no episode cut), and LIOM's encoder network (LSTM 128, Linear 128 + ReLU)
with a softmax head is trained *directly* on the opponent's id, cross-entropy at every step,
backpropagated through all 20 steps, on 70% of the episodes, from two inputs: LIOM's own
(o1, previous a1, previous r1) and FIOM's (o-1, previous a-1). Prints the held-out accuracy at
steps 5, 10 and 20 for each input. Episodes that end before step 20 are left out.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from liom_agent_node.inference import one_hot_codes
from liom_env_node.environments import load_environment
from liom_trainer.checkpoint import load_training_checkpoint, read_checkpoint_config
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor
from liom_trainer.training import build_arena, build_learner

STEPS = 20
SEED = 11
EPOCHS = 60
BATCH = 256
Array = NDArray[np.float32]


def play(run: Path, episodes: int) -> tuple[Array, Array, NDArray[np.int64]]:
    """(LIOM inputs, FIOM inputs) (episodes, STEPS, width) and the opponent ids of the full episodes."""
    path = run / 'checkpoint.npz'
    config = read_checkpoint_config(path)
    spec = load_environment(config.env)
    spaces = spec.spaces()
    learner = build_learner(config, spec, spaces)
    load_training_checkpoint(path, learner)
    actor = ArenaActor(build_arena(config, spec, episodes, SEED), learner.model, method('liom'))
    actor.reset(SEED)
    local, privileged = [], []
    previous_opponent_action = np.zeros((episodes, sum(spaces.opponent_action_sizes)), np.float32)
    ended = np.zeros(episodes, np.bool_)
    identity = np.zeros(episodes, np.int64)
    for t in range(STEPS):
        acted = actor.step()
        if t == 0:
            identity = acted.arena.opponent_id.copy()
        encoder_input = acted.encoder_input
        assert encoder_input is not None
        local.append(encoder_input)
        privileged.append(np.concatenate([acted.opponent_observation, previous_opponent_action], axis=1))
        previous_opponent_action = one_hot_codes(acted.arena.opponent_action, spaces.opponent_action_sizes)
        ended |= acted.done
    keep = ~ended
    return np.stack(local, 1)[keep], np.stack(privileged, 1)[keep], identity[keep]


class IdentityClassifier(nn.Module):
    """LIOM's encoder network with a softmax over opponent ids in place of the Gaussian head."""

    def __init__(self, input_dim: int, classes: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(input_dim, 128, batch_first=True)
        self.head = nn.Sequential(nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, classes))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Logits at every step, (batch, steps, classes)."""
        hidden, _ = self.lstm(inputs)
        logits: torch.Tensor = self.head(hidden)
        return logits


def held_out_accuracy(inputs: Array, identity: NDArray[np.int64], steps: tuple[int, ...]) -> list[float]:
    """Train on 70% of the episodes, return the accuracy on the rest at each of ``steps`` (1-based)."""
    torch.manual_seed(SEED)
    x = torch.from_numpy(inputs)
    x = (x - x.mean((0, 1))) / (x.std((0, 1)) + 1e-6)
    y = torch.from_numpy(identity)
    fit = int(0.7 * len(y))
    classifier = IdentityClassifier(x.shape[2], 10)
    optimiser = torch.optim.Adam(classifier.parameters(), lr=1e-3)
    for _ in range(EPOCHS):
        order = torch.randperm(fit)
        for begin in range(0, fit, BATCH):
            rows = order[begin : begin + BATCH]
            logits = classifier(x[rows])
            target = y[rows, None].expand(-1, x.shape[1])
            loss = nn.functional.cross_entropy(logits.reshape(-1, 10), target.reshape(-1))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        predicted = classifier(x[fit:]).argmax(2)
    return [(predicted[:, step - 1] == y[fit:]).float().mean().item() for step in steps]


def main() -> None:
    """Print the held-out accuracy of the opponent id from each input."""
    run = Path(sys.argv[1])
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 10_000
    torch.set_num_threads(1)
    local, privileged, identity = play(run, episodes)
    steps = (5, 10, 20)
    print(f'{run}: {len(identity)} episodes of {episodes} last {STEPS} steps; 70% fit, 30% held out')
    for name, inputs in (("LIOM's input (o1, a1, r1)", local), ("FIOM's input (o-1, a-1)", privileged)):
        accuracy = held_out_accuracy(inputs, identity, steps)
        text = ', '.join(f'step {s} {a:.3f}' for s, a in zip(steps, accuracy, strict=True))
        print(f'| {name} | {text} |')


if __name__ == '__main__':
    main()
