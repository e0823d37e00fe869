"""How large the encoder's gate pre-activations start, and the input scale that sizes them.

PyTorch initialises an LSTM uniformly within 1/sqrt(lstm_size): sized for the LSTM's width, not
for its input. On the particle tasks' inputs (a few dozen values of std 0.4-1.5) the gates'
pre-activations from the input then have a std of about 0.16, where the gates are nearly linear
and LIOM's encoder learnt nothing for a million steps; its input times 10 (std 1.6) learnt the
opponent within them (``results/ablations/sl_input_scale.md``). ``liom input-scale`` measures
that std on the untrained policy's own rollouts of any environment and names the
``--encoder-input-scale`` that brings it to :data:`TARGET_PREACTIVATION_STD`.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_agent_node.encoder import OpponentEncoder
from liom_env_node.environments import load_environment
from liom_trainer.config import PRESETS, TrainConfig
from liom_trainer.methods import method
from liom_trainer.rollout import ArenaActor, RolloutCollector
from liom_trainer.training import build_arena, build_learner

__all__ = [
    'TARGET_PREACTIVATION_STD',
    'PreactivationScale',
    'add_parser',
    'measure_preactivation',
    'preactivation_std',
]

TARGET_PREACTIVATION_STD = 1.6
"""The std at which the particle tasks' encoder learnt (their input times 10); foraging's
unscaled inputs give 1.4, and times 10 saturated its gates."""


@dataclass(frozen=True)
class PreactivationScale:
    """The std of the encoder gates' pre-activations from the input, at initialisation."""

    env: str
    """Environment measured."""
    method: str
    """Method whose encoder input was measured."""
    input_scale: float
    """The ``encoder_input_scale`` measured with."""
    std: float
    """Std of (input times scale) @ W_ih over every gate and row."""
    rows: int
    """Encoder inputs measured (steps times copies)."""

    @property
    def suggested_scale(self) -> float:
        """The input scale that would give :data:`TARGET_PREACTIVATION_STD`."""
        return self.input_scale * TARGET_PREACTIVATION_STD / self.std


def measure_preactivation(config: TrainConfig, chunks: int = 40) -> PreactivationScale:
    """Roll the untrained policy of ``config`` out for ``chunks`` chunks and measure its encoder.

    The weights are the run's initial ones (``config.seed``); nothing is trained.

    Raises:
        ValueError: The method has no encoder, or ``chunks`` is below 1.
    """
    if chunks < 1:
        msg = f'chunks must be at least 1, got {chunks}'
        raise ValueError(msg)
    chosen = method(config.method)
    if not chosen.has_opponent_model:
        msg = f'method {config.method!r} has no encoder to measure'
        raise ValueError(msg)
    spec = load_environment(config.env)
    learner = build_learner(config, spec, spec.spaces())
    encoder = learner.model.encoder
    assert encoder is not None  # an opponent model has one
    actor = ArenaActor(build_arena(config, spec, config.num_envs, config.seed), learner.model, chosen)
    actor.reset(config.seed)
    collector = RolloutCollector(actor, config.rollout_length)
    steps = []
    for _ in range(chunks):
        chunk = collector.collect()
        assert chunk.encoder_input is not None
        steps.append(chunk.encoder_input[: config.rollout_length].reshape(-1, encoder.input_dim).numpy())
    rows = np.concatenate(steps)
    std = preactivation_std(encoder, rows)
    return PreactivationScale(config.env, config.method, encoder.input_scale, std, len(rows))


def preactivation_std(encoder: OpponentEncoder, rows: NDArray[np.float32]) -> float:
    """Std of the gates' pre-activations from ``rows`` (inputs, (n, input_dim)) as ``encoder`` reads them."""
    weights = encoder.lstm.all_weights[0][0].detach().numpy()  # W_ih, (4 lstm_size, input_dim)
    return float((rows * np.float32(encoder.input_scale) @ weights.T).std())


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom input-scale``."""
    parser = commands.add_parser(
        'input-scale',
        help="the encoder gates' initial pre-activations, and the --encoder-input-scale that sizes them",
    )
    parser.add_argument('--env', required=True, help='a built-in environment or package.module:attribute')
    parser.add_argument('--method', default='liom', help='a method with an encoder (default liom)')
    parser.add_argument(
        '--preset', choices=PRESETS, default='default', help='the configuration (default: default)'
    )
    parser.add_argument(
        '--encoder-input-scale',
        type=float,
        default=None,
        help="measure at this scale (default: the preset's)",
    )
    parser.add_argument(
        '--chunks', type=int, default=40, help='chunks of the untrained policy to measure (default 40)'
    )
    parser.add_argument(
        '--seed', type=int, default=0, help='seed of the weights and the rollouts (default 0)'
    )
    parser.set_defaults(run=_run)


def _run(arguments: argparse.Namespace) -> int:
    values = {'env': arguments.env, 'method': arguments.method, 'seed': arguments.seed}
    if arguments.encoder_input_scale is not None:
        values['encoder_input_scale'] = arguments.encoder_input_scale
    measured = measure_preactivation(TrainConfig.from_preset(arguments.preset, **values), arguments.chunks)
    print(
        f"{measured.env} ({measured.method}, encoder input scale {measured.input_scale:g}): the gates' "
        f'pre-activations from the input have std {measured.std:.3f} at initialisation '
        f'({measured.rows:,} inputs); --encoder-input-scale {measured.suggested_scale:.3g} gives '
        f'{TARGET_PREACTIVATION_STD}'
    )
    return 0
