"""How much of who the opponent is can any encoder of LIOM's shape learn from 20 foraging steps?

Usage: python results/lbf_identifiable.py RUN [--episodes N] [--truncate T] [--objective O] [--probe P]

The VAE's encoders name the opponent 18-20% of the time at step 20 (`lbf_probe.py`, chance 10%).
That is either all that 20 steps reveal, or the VAE's objective does not ask for more. This
separates the two: RUN's checkpoint plays N episodes (initial states, opponents and sampling from
seed 11, no episode cut), and LIOM's encoder network (LSTM 128, Linear 128 + ReLU) is trained
offline on 70% of them from two inputs, LIOM's own (o1, previous a1, previous r1) and FIOM's
(o-1, previous a-1); prints the held-out accuracy of the opponent id at steps 5, 10 and 20 for each.

- ``--objective id`` (default): a softmax head on the opponent's id, cross-entropy at every step.
- ``--objective vae``: the Gaussian head and the decoder trained on the VAE loss (9) as the trainer
  has it (the default preset's IMQ MMD, lambda 1, z sampled; learning rate 7e-4, clipped to 0.5;
  40 episodes per update, 20 epochs);
  the id is then read from mu(z) by `lbf_probe.py`'s held-out linear probe, as for a trained run.
- ``--objective authors``: the same, with the loss of the authors' foraging code (no MMD, z = mu,
  the decoder's action net reading z alone).
- ``--objective untrained``: the VAE's encoder as initialised, no update: the control for the
  probes, what they read from the inputs through a random network.
- ``--probe mlp``: mu(z) read by a probe with one hidden layer instead (what it holds non-linearly).

With ``--truncate T`` the gradient reaches back T steps only, as the trainer's truncated BPTT over
5-step chunks: each T-step chunk is one optimiser step, starting from the state the previous chunk
ended in, with no gradient into it. Episodes that end before step 20 are left out. The episodes
played are kept in runs/lbf_identifiable/ for the next invocation with the same RUN and N.
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from lbf_probe import PROBES
from numpy.typing import NDArray
from torch import nn

from liom_agent_node.encoder import EncoderState, OpponentEncoder
from liom_agent_node.inference import one_hot_codes
from liom_env_node.environments import load_environment
from liom_trainer.checkpoint import load_training_checkpoint, read_checkpoint_config
from liom_trainer.decoder import OpponentDecoder
from liom_trainer.losses import vae_loss
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor
from liom_trainer.training import build_arena, build_learner

STEPS = 20
SEED = 11
EPOCHS = 60
BATCH = 256
VAE_EPOCHS = 20
VAE_BATCH = 40
"""Episodes per VAE update: in 5-step chunks 200 rows, the trainer's VAE batch (4 chunks x 10 copies)."""
LATENT = 15
PROBED_STEPS = (5, 10, 20)
Array = NDArray[np.float32]


class Played(NamedTuple):
    """The full episodes' first STEPS steps, batch-major: (episodes, STEPS, width) each."""

    local: Array
    """LIOM's encoder input."""
    privileged: Array
    """FIOM's encoder input."""
    opponent_observation: Array
    opponent_action: NDArray[np.int64]
    opponent_action_sizes: tuple[int, ...]
    identity: NDArray[np.int64]
    """The opponent's id, (episodes,)."""


def play(run: Path, episodes: int) -> Played:
    """Play RUN's checkpoint for STEPS steps of ``episodes`` copies; keep the episodes still going."""
    path = run / 'checkpoint.npz'
    config = read_checkpoint_config(path)
    spec = load_environment(config.env)
    spaces = spec.spaces()
    learner = build_learner(config, spec, spaces)
    load_training_checkpoint(path, learner)
    actor = ArenaActor(build_arena(config, spec, episodes, SEED), learner.model, method('liom'))
    actor.reset(SEED)
    sizes = spaces.opponent_action_sizes
    local, privileged, opponent_observation, opponent_action = [], [], [], []
    previous_opponent_action = np.zeros((episodes, sum(sizes)), np.float32)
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
        opponent_observation.append(acted.opponent_observation)
        opponent_action.append(acted.arena.opponent_action)
        previous_opponent_action = one_hot_codes(acted.arena.opponent_action, sizes)
        ended |= acted.done
    keep = ~ended
    return Played(
        np.stack(local, 1)[keep],
        np.stack(privileged, 1)[keep],
        np.stack(opponent_observation, 1)[keep],
        np.stack(opponent_action, 1)[keep],
        sizes,
        identity[keep],
    )


def played(run: Path, episodes: int) -> Played:
    """:func:`play`, kept in runs/lbf_identifiable/ (keyed by RUN and ``episodes``)."""
    cache = Path('runs/lbf_identifiable') / f'{str(run).strip("/").replace("/", "_")}_{episodes}.npz'
    if cache.exists():
        with np.load(cache) as kept:
            if set(kept.files) == set(Played._fields):
                return Played(**{name: kept[name] for name in Played._fields})._replace(
                    opponent_action_sizes=tuple(int(size) for size in kept['opponent_action_sizes'])
                )
    result = play(run, episodes)
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, **result._asdict())
    return result


class IdentityClassifier(nn.Module):
    """LIOM's encoder network with a softmax over opponent ids in place of the Gaussian head."""

    def __init__(self, input_dim: int, classes: int) -> None:
        super().__init__()
        self.lstm = nn.LSTM(input_dim, 128, batch_first=True)
        self.head = nn.Sequential(nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, classes))

    def chunk(
        self, inputs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Logits at every step of a chunk that starts from ``state`` (``None``: zero), and the end state."""
        hidden, end = self.lstm(inputs, state)
        logits: torch.Tensor = self.head(hidden)
        return logits, (end[0], end[1])


def _standardised(inputs: Array) -> torch.Tensor:
    x = torch.from_numpy(inputs)
    return (x - x.mean((0, 1))) / (x.std((0, 1)) + 1e-6)


def _chunks(steps: int, truncate: int) -> list[slice]:
    length = truncate or steps
    return [slice(start, start + length) for start in range(0, steps, length)]


def identity_accuracy(inputs: Array, game: Played, truncate: int) -> list[float]:
    """Train the classifier on the first 70% of the episodes; accuracy on the rest at PROBED_STEPS."""
    torch.manual_seed(SEED)
    x, y = _standardised(inputs), torch.from_numpy(game.identity)
    fit = int(0.7 * len(y))
    classifier = IdentityClassifier(x.shape[2], 10)
    optimiser = torch.optim.Adam(classifier.parameters(), lr=1e-3)
    for _ in range(EPOCHS):
        order = torch.randperm(fit)
        for begin in range(0, fit, BATCH):
            rows = order[begin : begin + BATCH]
            state: tuple[torch.Tensor, torch.Tensor] | None = None
            for steps in _chunks(x.shape[1], truncate):
                logits, state = classifier.chunk(x[rows, steps], state)
                target = y[rows, None].expand(-1, logits.shape[1])
                loss = nn.functional.cross_entropy(logits.reshape(-1, 10), target.reshape(-1))
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                state = (state[0].detach(), state[1].detach())
    with torch.no_grad():
        predicted = classifier.chunk(x[fit:], None)[0].argmax(2)
    return [(predicted[:, step - 1] == y[fit:]).float().mean().item() for step in PROBED_STEPS]


def vae_probe_accuracy(
    inputs: Array,
    game: Played,
    truncate: int,
    authors: bool = False,
    probe: str = 'linear',
    epochs: int = VAE_EPOCHS,
) -> list[float]:
    """Train encoder and decoder on (9) with the first 70% of the episodes; probe mu(z) on them all.

    ``authors``: the loss of the authors' foraging code instead (``lb_foraging/agent.py``): no MMD,
    z = mu (their encoder has no variance), the action net reading z alone. ``epochs`` 0 probes
    the encoder as initialised: what the probe reads from the inputs through an untrained network.
    """
    torch.manual_seed(SEED)
    x = _standardised(inputs).transpose(0, 1).contiguous()  # time-major, as the trainer's chunks
    target_observation = torch.from_numpy(game.opponent_observation).transpose(0, 1)
    target_action = torch.from_numpy(game.opponent_action).transpose(0, 1)
    episodes = x.shape[1]
    fit = int(0.7 * episodes)
    encoder = OpponentEncoder(x.shape[2], LATENT)
    decoder = OpponentDecoder(
        LATENT, target_observation.shape[2], game.opponent_action_sizes, reads_observation=not authors
    )
    parameters = [*encoder.parameters(), *decoder.parameters()]
    optimiser = torch.optim.Adam(parameters, lr=7e-4)
    no_start = torch.zeros(STEPS, VAE_BATCH, dtype=torch.bool)
    for _ in range(epochs):
        order = torch.randperm(fit)
        for begin in range(0, fit - VAE_BATCH + 1, VAE_BATCH):
            rows = order[begin : begin + VAE_BATCH]
            state = encoder.initial_state(VAE_BATCH)
            for steps in _chunks(STEPS, truncate):
                q, state = encoder.sequence(x[steps, rows], no_start[steps], state)
                mean, log_variance = q.mean.reshape(-1, LATENT), q.log_variance.reshape(-1, LATENT)
                z = mean if authors else mean + torch.exp(0.5 * log_variance) * torch.randn_like(mean)
                observation = target_observation[steps, rows].reshape(len(z), -1)
                loss = vae_loss(
                    decoder.observation(z),
                    observation,
                    decoder.action(observation, z),
                    target_action[steps, rows].reshape(len(z), -1),
                    z,
                    torch.randn_like(z),
                    mmd_weight=0.0 if authors else 1.0,
                    mmd_kernel='imq',
                ).total
                optimiser.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(parameters, 0.5)
                optimiser.step()
                state = EncoderState(state.hidden.detach(), state.cell.detach())
    with torch.no_grad():
        q, _ = encoder.sequence(
            x, torch.zeros(STEPS, episodes, dtype=torch.bool), encoder.initial_state(episodes)
        )
    # The probe fits its own first 70% and scores the rest: the episodes the VAE never saw.
    return [PROBES[probe](q.mean[step - 1].numpy(), game.identity) for step in PROBED_STEPS]


def main() -> None:
    """Print the held-out accuracy of the opponent id from each input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('run', type=Path, help='a run directory with checkpoint.npz')
    parser.add_argument('--episodes', type=int, default=10_000, help='episodes to play')
    parser.add_argument('--truncate', type=int, default=0, help='BPTT chunk length (0: all 20 steps)')
    parser.add_argument(
        '--objective',
        choices=('id', 'vae', 'authors', 'untrained'),
        default='id',
        help='what the encoder learns',
    )
    parser.add_argument(
        '--probe', choices=('linear', 'mlp'), default='linear', help='how mu(z) is read (vae, authors)'
    )
    parser.add_argument(
        '--inputs', choices=('both', 'liom'), default='both', help="FIOM's too, or LIOM's only"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    game = played(args.run, args.episodes)
    print(
        f'{args.run}: {len(game.identity)} episodes of {args.episodes} last {STEPS} steps; 70% fit, '
        f'30% held out; objective {args.objective}; gradient through {args.truncate or STEPS} steps; '
        f'probe {args.probe}'
    )
    accuracy_of: dict[str, Callable[[Array, Played, int], list[float]]] = {
        'id': identity_accuracy,
        'vae': functools.partial(vae_probe_accuracy, probe=args.probe),
        'authors': functools.partial(vae_probe_accuracy, authors=True, probe=args.probe),
        'untrained': functools.partial(vae_probe_accuracy, probe=args.probe, epochs=0),
    }
    inputs_by_name = [("LIOM's input (o1, a1, r1)", game.local), ("FIOM's input (o-1, a-1)", game.privileged)]
    for name, inputs in inputs_by_name[: 1 if args.inputs == 'liom' else 2]:
        accuracy = accuracy_of[args.objective](inputs, game, args.truncate)
        text = ', '.join(f'step {s} {a:.3f}' for s, a in zip(PROBED_STEPS, accuracy, strict=True))
        print(f'| {name} | {text} |')


if __name__ == '__main__':
    main()
