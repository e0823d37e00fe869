"""Training configuration, one line per field, and the named presets it can start from.

The field defaults are the ``default`` preset: the paper's hyperparameters (Appendix D) with the
changes our runs justify (``results/README.md``), and, for the environments listed in
:data:`DEFAULT_BY_ENVIRONMENT`, the encoder settings measured best there. ``paper`` is the paper's
text as written and ``authors`` the paper plus each choice of the authors' public code (GitHub
``uoe-agents/LIAM``); every value a preset sets is listed, with its source, in the trainer README
("Presets").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

from liom_env_node.environments import OPPONENT_SETS
from liom_trainer.methods import method

__all__ = [
    'BEFORE_THE_FIELD',
    'DEFAULT_BY_ENVIRONMENT',
    'GRADIENTS',
    'INITIALISATIONS',
    'LATENT_DIMS',
    'MMD_KERNELS',
    'OPPONENT_MODEL_FIELDS',
    'PER_RUN_FIELDS',
    'PRESETS',
    'StepCountError',
    'TrainConfig',
    'command_line_options',
    'field_help',
    'preset_values',
    'step_count',
]

_STEP_SUFFIXES = {'k': 1_000, 'm': 1_000_000, 'g': 1_000_000_000}


class StepCountError(argparse.ArgumentTypeError, ValueError):
    """Not a step count; as an argparse ``type``, its message is what the user sees."""


def step_count(text: str) -> int:
    """A step count as a user writes it: ``50000``, ``50_000``, ``5e4``, ``250k``, ``10M``, ``1.5M``.

    Raises:
        StepCountError: ``text`` is not a whole number of steps >= 0 (a ``ValueError``).
    """
    cleaned = text.strip().replace('_', '')
    scale = _STEP_SUFFIXES.get(cleaned[-1:].lower(), 1)
    number = cleaned[:-1] if scale > 1 else cleaned
    try:
        value = float(number) * scale
    except ValueError:
        value = float('nan')
    if not (value >= 0 and value.is_integer()):
        msg = f'{text!r} is not a whole number of steps >= 0 (for example 50000, 5e4, 250k, 10M)'
        raise StepCountError(msg)
    return int(value)


LATENT_DIMS = {
    'speaker_listener': 15,
    'speaker_listener_euclidean': 15,
    'speaker_listener_mpe': 15,
    'double_speaker_listener': 20,
    'double_speaker_listener_euclidean': 20,
    'double_speaker_listener_mpe': 20,
    'level_based_foraging': 15,
    'level_based_foraging_full_sight': 15,
}
"""The paper's latent size per environment; other environments get 15."""

PRESETS = ('default', 'paper', 'authors')
"""Named starting points of a configuration (see :func:`preset_values`)."""

INITIALISATIONS = ('torch', 'orthogonal')
"""Initial weights of the actor-critic: torch's default, or orthogonal (trunk gain sqrt 2, policy
logits 0.01, value 1, zero biases)."""

MMD_KERNELS = ('gaussian', 'imq')
"""The MMD's kernel of r^2 = ||x - y||^2: Gaussian exp(-r^2 / s), or inverse multiquadratic
s / (s + r^2), whose heavy tail keeps a gradient towards the prior for samples far from it."""

GRADIENTS = ('auto', 'hand', 'autograd')
"""How the update's gradient is computed: the NumPy hand gradient where it covers the
configuration, else autograd (auto); always one of them (hand refuses what it does not cover)."""

_PAPER: dict[str, Any] = {
    'entropy_coef': 1e-3,
    'value_coef': 1.0,
    'return_normalization': False,
    'reward_normalization': False,
    'reward_scale': 1.0,
    'bootstrap_truncated': False,
    'init': 'torch',
    'mmd_weight': 1.0,
    'separate_vae_clipping': False,
    'vae_replay': 0,
    'a2c_warmup_steps': 0,
    'value_huber_delta': 0.0,
    'mmd_kernel': 'gaussian',
}
"""Appendix D as written (where the paper is silent: the field's default)."""

_SPEAKER_LISTENER_ENCODER: dict[str, Any] = {'encoder_input_scale': 10.0, 'vae_replay': 0}

_DOUBLE_SPEAKER_LISTENER_ENCODER: dict[str, Any] = {'encoder_input_scale': 3.0, 'vae_replay': 1}

DEFAULT_BY_ENVIRONMENT: dict[str, dict[str, Any]] = {
    # input_scale_10m: at scale 10 without the replay LIOM made -6.80 +- 0.11 at 10M steps (three
    # replayed chunks unscaled: -6.795 +- 0.091) at twice the speed; sl_input_scale: the observation
    # term 0.105 at 1M (unscaled without the replay 0.326).
    'speaker_listener': _SPEAKER_LISTENER_ENCODER,
    'speaker_listener_mpe': _SPEAKER_LISTENER_ENCODER,
    # input_scale_10m: without the replay LIOM made 0.2349 +- 0.0073 at 10M steps (three replayed
    # chunks: 0.2355 +- 0.0045) at 0.9 times the paper preset's speed, not 0.57; foraging's input
    # needs no scale (pre-activations of std 1.4; times 10 saturated the gates).
    'level_based_foraging_full_sight': {'vae_replay': 0},
    # lbf_sight4_replay_10m: at sight 4 too LIOM made as much without the replay, 0.1675 +- 0.0044
    # against 0.1654 +- 0.0055 with three chunks at 10M steps (5 seeds each); the chunks halve the speed.
    'level_based_foraging': {'vae_replay': 0},
    # dsl_replay_1_scale_3_10m: one replayed chunk with the input times 3 made -12.64 +- 0.41 at
    # 10M steps (three chunks unscaled -13.34 +- 0.11, none -15.39 +- 0.17, NOM -15.45 +- 0.12) at
    # 1.2-2.0 times three chunks' speed; FIOM there dsl_fiom_replay_1_scale_3_10m.
    'double_speaker_listener': _DOUBLE_SPEAKER_LISTENER_ENCODER,
    'double_speaker_listener_mpe': _DOUBLE_SPEAKER_LISTENER_ENCODER,
}
"""What the ``default`` preset sets over the field defaults for an environment. Elsewhere (a
user's own environment) the encoder reads its input unscaled with three replayed chunks per VAE
batch, the setting that learned on all three tasks; ``liom input-scale`` measures what a new
environment's input gives."""

OPPONENT_MODEL_FIELDS = (
    'vae_learning_rate',
    'vae_adam_beta1',
    'separate_vae_clipping',
    'lstm_size',
    'latent_dim',
    'mmd_weight',
    'mmd_scale',
    'mmd_kernel',
    'mmd_prior_samples',
    'action_reconstruction_weight',
    'decoder_reads_observation',
    'latent_sampling',
    'sigma_max',
    'encoder_input_scale',
    'vae_replay',
    'vae_replay_capacity',
    'vae_replay_steps',
    'vae_replay_trains_encoder',
)
"""Fields that change only the encoder and the decoder: a method without them ignores them."""

BEFORE_THE_FIELD: dict[str, Any] = {'mmd_kernel': 'gaussian'}
"""What a configuration stored before a field existed ran with, where that is not the field's
default today: :meth:`TrainConfig.from_json` reads a missing field as this, so that a run
resumed under a newer default keeps its own behaviour (or is refused as different)."""

PER_RUN_FIELDS = ('env', 'method', 'seed', 'total_steps', 'preset', 'torch_threads', 'gradients')
"""Fields that name a run or how fast it is computed rather than what it learns with."""


def preset_values(preset: str, env: str) -> dict[str, Any]:
    """The field values ``preset`` sets for ``env`` (fields it leaves at their defaults omitted).

    Raises:
        ValueError: ``preset`` is not one of :data:`PRESETS`.
    """
    if preset == 'default':
        return dict(DEFAULT_BY_ENVIRONMENT.get(env, {}))
    if preset == 'paper':
        return dict(_PAPER)
    if preset == 'authors':
        foraging = env.startswith('level_based_foraging')
        return {
            **_PAPER,
            # run_tests.py: 0.01 for double speaker-listener; lb_foraging/agent.py: 0.001.
            'entropy_coef': 1e-3 if foraging else 1e-2,
            # lb_foraging/models.py: the decoder's action net reads z alone (models.py: [z, o-1]).
            'decoder_reads_observation': not foraging,
            # agent.py: value_loss_coef 0.5 times the 0.5 squared error.
            'value_coef': 0.5,
            # double_speaker_listener/storage.py: value targets normalised by running statistics.
            'return_normalization': True,
            # agent.py: the encoder and the decoder are clipped to 0.5 each.
            'separate_vae_clipping': True,
        }
    msg = f'unknown preset {preset!r}: use one of {", ".join(PRESETS)}'
    raise ValueError(msg)


def command_line_options(options: dict[str, Any]) -> list[str]:
    """``liom train`` flags that set ``options`` (TrainConfig field -> value)."""
    flags: list[str] = []
    for name, value in options.items():
        flag = '--' + name.replace('_', '-')
        if isinstance(value, bool):
            flags.append(flag if value else '--no-' + flag[2:])
        else:
            flags += [flag, str(value)]
    return flags


def _option(default: Any, help_text: str) -> Any:
    return field(default=default, metadata={'help': help_text})


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run; stored with its checkpoints."""

    env: str = _option('speaker_listener', 'environment: a built-in name or package.module:attribute')
    preset: str = _option(
        'default', 'named settings the other values started from: default, paper or authors'
    )
    method: str = _option(
        'liom', 'learner: liom, fiom, nom, liom_obs_act, liom_obs_rew, liom_act_rew or nom_id'
    )
    seed: int = _option(0, 'seed of the environments, opponents, initial weights and sampling')
    total_steps: int = _option(10_000_000, 'environment steps to train for, summed over the parallel copies')
    num_envs: int = _option(10, 'parallel environment copies E')
    rollout_length: int = _option(5, 'steps per copy between updates (also the truncated-BPTT length)')
    stagger_steps: int = _option(
        0, "cut the copies' first episodes at spread lengths below this, so updates mix phases (0: off)"
    )
    gamma: float = _option(0.99, 'discount factor')
    reward_scale: float = _option(1.0, 'the A2C loss sees rewards times this (returns are logged unscaled)')
    return_normalization: bool = _option(
        False, 'the value head predicts returns standardised by their running mean and std'
    )
    reward_normalization: bool = _option(
        True, "rewards divided by the running std of each copy's discounted return"
    )
    bootstrap_truncated: bool = _option(
        True, 'bootstrap time-limit truncations from V(last observation) rather than ending the return there'
    )
    gae_lambda: float = _option(0.95, 'lambda of generalised advantage estimation')
    entropy_coef: float = _option(1e-2, 'entropy bonus beta in the A2C loss (8)')
    value_coef: float = _option(0.5, 'weight of the 1/2 squared value error in the A2C loss (8)')
    value_huber_delta: float = _option(
        1.0, 'value error beyond which the value loss grows linearly (Huber); 0 = squared error, as (8)'
    )
    normalize_advantage: bool = _option(False, 'standardise advantages over each update batch')
    a2c_learning_rate: float = _option(3e-4, 'Adam learning rate of the actor-critic')
    a2c_warmup_steps: int = _option(
        200_000, "environment steps over which the actor-critic's learning rate rises linearly from 0"
    )
    vae_learning_rate: float = _option(7e-4, 'Adam learning rate of encoder and decoder (VAE loss 9)')
    vae_adam_beta1: float = _option(
        0.9, "Adam's beta1 of encoder and decoder: the decay of their gradient's running mean"
    )
    max_grad_norm: float = _option(0.5, 'gradient-norm clip, applied to actor-critic and VAE separately')
    separate_vae_clipping: bool = _option(False, 'clip the encoder and the decoder each on its own')
    adam_eps: float = _option(1e-8, "Adam's epsilon (torch's default; the paper does not give one)")
    init: str = _option('orthogonal', 'initial actor-critic weights: torch or orthogonal')
    gradients: str = _option('auto', 'update gradient: auto, hand (NumPy, fast) or autograd (any option)')
    hidden_size: int = _option(128, 'width of every hidden layer')
    lstm_size: int = _option(128, 'width of the encoder LSTM')
    latent_dim: int = _option(0, "size of z; 0 = the paper's size for the environment (15, 20, 15; else 15)")
    mmd_weight: float = _option(1.0, 'lambda, the weight of the MMD term in the VAE loss (9)')
    mmd_scale: float = _option(
        0.0, "scale s of the MMD's kernel; 0 = the latent size (gaussian) or twice it (imq)"
    )
    mmd_kernel: str = _option(
        'imq', "the MMD's kernel: imq s/(s + r^2) or gaussian exp(-r^2/s) (the paper's)"
    )
    mmd_prior_samples: int = _option(
        0, 'prior samples drawn for each MMD estimate (eq. 3); 0 = as many as the batch has rows'
    )
    action_reconstruction_weight: float = _option(
        1.0, "weight of the decoder's action term in the VAE loss (9)"
    )
    decoder_reads_observation: bool = _option(
        True, "the decoder's action net reads [o-1, z] (eq. 7); off: z alone (authors' foraging code)"
    )
    latent_sampling: bool = _option(
        True, 'the decoder reads z sampled from q(z) (reparameterised); off: its mean'
    )
    sigma_max: float = _option(
        0.0, 'upper bound on the std of q(z) in the VAE loss; 0 = none (autograd only)'
    )
    encoder_input_scale: float = _option(
        1.0, 'the encoder reads its per-step input times this (1: as it comes)'
    )
    vae_replay: int = _option(
        3, 'earlier chunks added to each VAE batch (0: the current chunk only, as Algorithm 1)'
    )
    vae_replay_capacity: int = _option(500, 'most recent chunks the VAE batches are drawn from')
    vae_replay_steps: int = _option(
        0, 'single steps of earlier chunks added to each VAE batch, each from its stored encoder state'
    )
    vae_replay_trains_encoder: bool = _option(
        True, "the earlier chunks' VAE loss trains the encoder too (off: the decoder alone)"
    )
    eval_every_episodes: int = _option(1000, 'evaluate after every this many training episodes')
    eval_episodes: int = _option(100, 'episodes per evaluation (embedding mean, stochastic policy)')
    opponent_ids: tuple[int, ...] = _option((), 'opponent ids to train and evaluate against; empty = all')
    opponent_set: str = _option(
        'training', 'opponent set: training, or held_out (opponents kept from training, for tests)'
    )
    batched: bool = _option(True, 'use the batched environment when there is one (False: PettingZoo)')
    torch_threads: int = _option(1, 'torch intra-op threads')

    def __post_init__(self) -> None:
        method(self.method)
        preset_values(self.preset, self.env)
        if self.return_normalization and self.bootstrap_truncated:
            # Measured: every speaker-listener seed diverged to NaN by 800k steps (trainer README).
            msg = (
                'return_normalization and bootstrap_truncated do not go together: bootstrapping '
                'every time limit makes the value targets depend on the statistics that standardise '
                'them without end, and the statistics diverge; turn one of them off'
            )
            raise ValueError(msg)
        for name, allowed in (
            ('init', INITIALISATIONS),
            ('gradients', GRADIENTS),
            ('mmd_kernel', MMD_KERNELS),
            ('opponent_set', OPPONENT_SETS),
        ):
            if getattr(self, name) not in allowed:
                msg = f'{name} must be one of {", ".join(allowed)}, got {getattr(self, name)!r}'
                raise ValueError(msg)
        positive = (
            'total_steps',
            'num_envs',
            'rollout_length',
            'hidden_size',
            'lstm_size',
            'eval_every_episodes',
            'vae_replay_capacity',
        )
        for name in (*positive, 'eval_episodes', 'torch_threads'):
            if getattr(self, name) < 1:
                msg = f'{name} must be at least 1, got {getattr(self, name)}'
                raise ValueError(msg)
        for name in (
            'a2c_learning_rate',
            'vae_learning_rate',
            'max_grad_norm',
            'adam_eps',
            'reward_scale',
            'encoder_input_scale',
        ):
            if not getattr(self, name) > 0:
                msg = f'{name} must be positive, got {getattr(self, name)}'
                raise ValueError(msg)
        for name in ('gamma', 'gae_lambda'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                msg = f'{name} must lie in [0, 1], got {getattr(self, name)}'
                raise ValueError(msg)
        if not 0.0 <= self.vae_adam_beta1 < 1.0:
            msg = f'vae_adam_beta1 must lie in [0, 1), got {self.vae_adam_beta1}'
            raise ValueError(msg)
        for name in (
            'entropy_coef',
            'mmd_weight',
            'mmd_scale',
            'mmd_prior_samples',
            'value_huber_delta',
            'latent_dim',
            'stagger_steps',
            'a2c_warmup_steps',
            'action_reconstruction_weight',
            'sigma_max',
            'vae_replay',
            'vae_replay_steps',
        ):
            if getattr(self, name) < 0:
                msg = f'{name} must not be negative, got {getattr(self, name)}'
                raise ValueError(msg)

    @classmethod
    def from_preset(cls, preset: str = 'default', **values: Any) -> TrainConfig:
        """The configuration ``preset`` gives for ``values['env']``, with ``values`` applied over it.

        Raises:
            ValueError: The preset is unknown or a value is bad.
        """
        env = values.get('env', cls.env)
        return cls(**{**preset_values(preset, env), **values, 'preset': preset})

    @property
    def latent_size(self) -> int:
        """The latent size this run uses."""
        return self.latent_dim or LATENT_DIMS.get(self.env, 15)

    def to_json(self) -> dict[str, Any]:
        """JSON form (lists for tuples)."""
        data = dataclasses.asdict(self)
        data['opponent_ids'] = list(self.opponent_ids)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_json`; unknown or ill-typed fields are errors.

        Raises:
            ValueError: A field is unknown or has a bad value.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            msg = f'unknown training configuration fields {unknown}'
            raise ValueError(msg)
        values = {**{name: value for name, value in BEFORE_THE_FIELD.items() if name not in data}, **data}
        if 'opponent_ids' in values:
            values['opponent_ids'] = tuple(int(i) for i in values['opponent_ids'])
        return cls(**values)

    def differences(self, other: TrainConfig, ignore: tuple[str, ...] = ('total_steps',)) -> list[str]:
        """Fields (except ``ignore``) on which two configurations differ, as 'name: a vs b'."""
        return [
            f'{f.name}: {getattr(self, f.name)!r} vs {getattr(other, f.name)!r}'
            for f in dataclasses.fields(self)
            if f.name not in ignore and getattr(self, f.name) != getattr(other, f.name)
        ]

    def preset_overrides(self) -> dict[str, Any]:
        """The fields on which this differs from its preset today.

        :data:`PER_RUN_FIELDS` are left out, and so are :data:`OPPONENT_MODEL_FIELDS` for a method
        without an opponent model, which they do not change.
        """
        preset = TrainConfig.from_preset(self.preset, env=self.env)  # a preset's values depend on env only
        ignored = (
            PER_RUN_FIELDS
            if method(self.method).has_opponent_model
            else PER_RUN_FIELDS + OPPONENT_MODEL_FIELDS
        )
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ignored and getattr(self, f.name) != getattr(preset, f.name)
        }

    def dumps(self) -> str:
        """Indented JSON text."""
        return json.dumps(self.to_json(), indent=2, sort_keys=True)


def field_help(name: str) -> str:
    """The one-line description of a :class:`TrainConfig` field."""
    return str(next(f.metadata['help'] for f in dataclasses.fields(TrainConfig) if f.name == name))
