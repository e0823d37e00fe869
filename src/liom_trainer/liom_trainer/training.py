"""The in-process trainer: Algorithm 1 over the batched environments, with evaluation and resuming.

A run lives in one directory::

    config.json       the TrainConfig (also stored in every checkpoint)
    evaluation.csv    one row per evaluation: the paper's protocol, plus training losses
    checkpoint.npz    the last resumable checkpoint (atomic replace)
    agent.npz         the last exported execution checkpoint (encoder + policy + config)

With a TensorBoard directory (``liom train --tensorboard DIR``, an output like the run directory,
not part of the configuration) every row of the CSV is logged there too, from the first, and the
last evaluation's mu(z) goes to the projector (:mod:`liom_trainer.tensorboard_log`).

Training is cut into segments at the evaluation points (every ``eval_every_episodes`` training
episodes, and the end). At the end of a segment the agent is evaluated, the CSV row and the
checkpoint are written, and every random stream is re-derived from (seed, segment) with fresh
episodes in every copy. Rerunning the same command on the directory resumes from the last
checkpoint, drops any CSV row written after it and reproduces the uninterrupted run exactly.
"""

from __future__ import annotations

import csv
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
import torch

from liom_agent_node.agent_model import AgentModel, AgentModelConfig, save_execution_checkpoint
from liom_agent_node.policy import ActorCritic
from liom_env_node.arena import Arena
from liom_env_node.environments import EnvironmentSpec, load_environment
from liom_env_node.pettingzoo_vector import make_vector_env
from liom_env_node.vector import EnvironmentSpaces
from liom_trainer.analyses import PAPER_STEP, decoder_accuracy
from liom_trainer.checkpoint import (
    TrainingProgress,
    load_training_checkpoint,
    read_checkpoint_config,
    save_training_checkpoint,
)
from liom_trainer.config import TrainConfig
from liom_trainer.decoder import OpponentDecoder
from liom_trainer.evaluation import Evaluation, evaluate
from liom_trainer.learner import METRICS, Learner
from liom_trainer.methods import Method, method
from liom_trainer.progress import ProgressLine
from liom_trainer.rollout import ArenaActor, RolloutCollector, encoder_input_dim
from liom_trainer.run_lock import RunDirectoryLock
from liom_trainer.tensorboard_log import TensorBoardLog

__all__ = [
    'CSV_COLUMNS',
    'RunFiles',
    'RunSummary',
    'build_arena',
    'build_learner',
    'configure_compute',
    'model_config',
    'orthogonal_init',
    'segment_seeds',
    'train',
]

CSV_COLUMNS = (
    'step',
    'episodes',
    'updates',
    'wall_time_s',
    'eval_return_mean',
    'eval_return_ci95',
    'eval_episodes',
    'eval_opponent_return_mean',
    'eval_entropy',
    'eval_deterministic_share',
    'eval_decoder_accuracy',
    'train_return_mean',
    *METRICS,
    'steps_per_second',
)
"""Columns of ``evaluation.csv``; the metric columns average the updates since the previous row.

``eval_decoder_accuracy`` is the paper's Fig. 5 over training: how often the decoder names the
opponent's action at the 20th step of the evaluation episodes (NaN without a decoder, or when no
episode lasted 20 steps)."""

_COLUMNS_BEFORE_DECODER_ACCURACY = tuple(c for c in CSV_COLUMNS if c != 'eval_decoder_accuracy')
"""The header of runs started before the decoder's accuracy was logged; resuming one adds the column."""


@dataclass(frozen=True)
class RunFiles:
    """Paths of a run directory."""

    root: Path

    @property
    def config(self) -> Path:
        """The run's configuration (JSON)."""
        return self.root / 'config.json'

    @property
    def evaluation(self) -> Path:
        """The evaluation CSV."""
        return self.root / 'evaluation.csv'

    @property
    def checkpoint(self) -> Path:
        """The resumable checkpoint."""
        return self.root / 'checkpoint.npz'

    @property
    def agent(self) -> Path:
        """The exported execution checkpoint."""
        return self.root / 'agent.npz'


@dataclass(frozen=True)
class RunSummary:
    """What a finished (or already complete) run reports."""

    progress: TrainingProgress
    final_return: float
    final_ci95: float
    resumed: bool


def segment_seeds(seed: int, segment: int) -> tuple[int, int, int]:
    """Seeds of (training arena and acting, VAE noise, evaluation) for one segment."""
    a, b, c = np.random.SeedSequence([seed, segment]).generate_state(3)
    return int(a), int(b), int(c)


def model_config(config: TrainConfig, spec: EnvironmentSpec, spaces: EnvironmentSpaces) -> AgentModelConfig:
    """The execution model's shapes for a run."""
    chosen = method(config.method)
    return AgentModelConfig(
        environment=spec.name,
        method=chosen.name,
        observation_dim=spaces.controlled_observation_dim
        + (len(spec.make_opponents()) if chosen.sees_opponent_id else 0),
        action_sizes=spaces.controlled_action_sizes,
        latent_dim=config.latent_size if chosen.has_opponent_model else 0,
        encoder_input_dim=encoder_input_dim(
            chosen,
            spaces.controlled_observation_dim,
            spaces.controlled_action_sizes,
            spaces.opponent_observation_dim,
            spaces.opponent_action_sizes,
        ),
        lstm_size=config.lstm_size,
        hidden_size=config.hidden_size,
        local_inputs=chosen.local_inputs,
        encoder_input_scale=config.encoder_input_scale,
    )


def configure_compute(config: TrainConfig) -> None:
    """Set this thread up for training: torch's thread count, and subnormal floats flushed to zero.

    Adam's second-moment estimates of weights that rarely receive gradient decay into the
    subnormal range (below 1.2e-38), where x86 arithmetic is several times slower (FTZ/DAZ; it
    applies to NumPy in this thread too). Values that small change nothing in training.
    """
    torch.set_num_threads(config.torch_threads)
    torch.set_flush_denormal(True)


def build_learner(config: TrainConfig, spec: EnvironmentSpec, spaces: EnvironmentSpaces) -> Learner:
    """Fresh networks (initialised from ``config.seed``) and their optimiser."""
    shapes = model_config(config, spec, spaces)
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        model = AgentModel(shapes)
        if config.init == 'orthogonal':
            orthogonal_init(model.policy)
        decoder = (
            OpponentDecoder(
                shapes.latent_dim,
                spaces.opponent_observation_dim,
                spaces.opponent_action_sizes,
                config.hidden_size,
                config.decoder_reads_observation,
            )
            if shapes.has_encoder
            else None
        )
    return Learner(model, decoder, config, torch.Generator().manual_seed(config.seed))


def orthogonal_init(policy: ActorCritic) -> None:
    """Orthogonal weights and zero biases for the actor-critic (``init='orthogonal'``).

    Gains as in common A2C/PPO practice: sqrt 2 for the ReLU trunk, 0.01 for the logits (a
    near-uniform first policy whose logits start small) and 1 for the value. The QR factorisation
    behind it runs on one thread: its rounding depends on the thread count (measured: 1e-6 apart
    between one and two threads), and a seed must give the same weights on any machine.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _orthogonal(policy)
    finally:
        torch.set_num_threads(threads)


def _orthogonal(policy: ActorCritic) -> None:
    with torch.no_grad():
        for layer in policy.trunk:
            if isinstance(layer, torch.nn.Linear):
                torch.nn.init.orthogonal_(layer.weight, gain=float(np.sqrt(2.0)))
                layer.bias.zero_()
        logits = policy.head.out_features - 1
        torch.nn.init.orthogonal_(policy.head.weight[:logits], gain=0.01)
        torch.nn.init.orthogonal_(policy.head.weight[logits:], gain=1.0)
        policy.head.bias.zero_()


def build_arena(config: TrainConfig, spec: EnvironmentSpec, copies: int, seed: int) -> Arena:
    """``copies`` copies of the environment with the configured opponents."""
    return Arena(
        make_vector_env(spec, copies, seed, batched=config.batched),
        spec.opponents(config.opponent_set),
        config.opponent_ids or None,
        seed,
    )


def _prepare_directory(config: TrainConfig, files: RunFiles) -> TrainConfig | None:
    """Check a run directory against ``config``; return the stored config when resuming."""
    if not files.checkpoint.exists():
        if files.evaluation.exists():
            # Starting over would overwrite evaluations no checkpoint can bring back.
            msg = (
                f'{files.root} holds an evaluation.csv but no checkpoint.npz to resume it from; '
                'choose another run directory, or move the CSV away to train this one again'
            )
            raise ValueError(msg)
        return None
    stored = read_checkpoint_config(files.checkpoint)
    differences = stored.differences(config)
    if differences:
        msg = (
            f'{files.root} holds a run with another configuration ({"; ".join(differences)}); '
            'choose another run directory or the same settings'
        )
        raise ValueError(msg)
    return stored


def _truncate_csv(path: Path, rows: int) -> None:
    with path.open(newline='') as stream:
        lines = list(csv.reader(stream))
    if lines and tuple(lines[0]) == _COLUMNS_BEFORE_DECODER_ACCURACY:
        at = CSV_COLUMNS.index('eval_decoder_accuracy')
        lines = [
            [*line[:at], 'eval_decoder_accuracy' if i == 0 else 'nan', *line[at:]]
            for i, line in enumerate(lines)
        ]
    if not lines or tuple(lines[0]) != CSV_COLUMNS:
        msg = f'{path}: not an evaluation CSV of this trainer (header {lines[:1]})'
        raise ValueError(msg)
    if len(lines) - 1 < rows:
        msg = f'{path} has {len(lines) - 1} rows but the checkpoint was written after {rows}'
        raise ValueError(msg)
    with path.open('w', newline='') as stream:
        csv.writer(stream).writerows(lines[: rows + 1])


def _decoder_accuracy(result: Evaluation, decoder: OpponentDecoder | None, seed: int) -> float:
    if decoder is None or result.embeddings is None or not (result.embeddings.step == PAPER_STEP - 1).any():
        return float('nan')
    return decoder_accuracy(result.embeddings, decoder, PAPER_STEP, seed)[0]


def _read_rows(path: Path) -> list[dict[str, float]]:
    with path.open(newline='') as stream:
        return [{name: float(value) for name, value in row.items()} for row in csv.DictReader(stream)]


def _append_row(path: Path, row: dict[str, float]) -> None:
    with path.open('a', newline='') as stream:
        csv.writer(stream).writerow([_format(row[column]) for column in CSV_COLUMNS])


def _format(value: float) -> str:
    return str(value) if isinstance(value, int) else f'{value:.6g}'


def train(
    config: TrainConfig,
    run_dir: Path,
    progress_stream: TextIO | None = sys.stderr,
    log: Callable[[str], None] = print,
    tensorboard: Path | None = None,
) -> RunSummary:
    """Train (or resume) the run in ``run_dir`` until ``config.total_steps``.

    ``tensorboard``, when given, receives every row of ``evaluation.csv`` (those of earlier runs of
    this command too) and the last evaluation's embeddings.

    Raises:
        ValueError: ``run_dir`` holds a run of another configuration, or its files disagree.
        RunDirectoryBusyError: Another training is writing to ``run_dir``.
        ArchiveError: Its checkpoint is damaged or does not fit the model.
    """
    configure_compute(config)
    run_dir.mkdir(parents=True, exist_ok=True)
    with RunDirectoryLock(run_dir):
        return _train_held(config, run_dir, progress_stream, log, tensorboard)


def _train_held(
    config: TrainConfig,
    run_dir: Path,
    progress_stream: TextIO | None,
    log: Callable[[str], None],
    tensorboard: Path | None,
) -> RunSummary:
    """:func:`train`, with the run directory held."""
    files = RunFiles(run_dir)
    resumed = _prepare_directory(config, files) is not None
    spec = load_environment(config.env)
    spaces = spec.spaces()
    chosen: Method = method(config.method)
    learner = build_learner(config, spec, spaces)
    arena = build_arena(config, spec, config.num_envs, config.seed)
    eval_arena = build_arena(config, spec, config.eval_episodes, config.seed)
    actor = ArenaActor(arena, learner.model, chosen, config.bootstrap_truncated)
    collector = RolloutCollector(actor, config.rollout_length)

    def evaluation(progress: TrainingProgress, keep_embeddings: bool = False) -> Evaluation:
        seed = segment_seeds(config.seed, progress.segment)[2]
        return evaluate(eval_arena, learner.model, chosen, seed, keep_embeddings)

    def evaluation_row(
        progress: TrainingProgress, metrics: list[float], train_returns: list[float], rate: float
    ) -> dict[str, float]:
        result = evaluation(progress, keep_embeddings=learner.decoder is not None)
        return {
            'step': progress.step,
            'episodes': progress.episodes,
            'updates': progress.updates,
            'wall_time_s': progress.wall_time,
            'eval_return_mean': result.mean,
            'eval_return_ci95': result.ci95,
            'eval_episodes': len(result.returns),
            'eval_opponent_return_mean': float(result.opponent_returns.mean()),
            'eval_entropy': result.entropy,
            'eval_deterministic_share': result.deterministic_share,
            'eval_decoder_accuracy': _decoder_accuracy(result, learner.decoder, config.seed),
            'train_return_mean': float(np.mean(train_returns)) if train_returns else float('nan'),
            **dict(zip(METRICS, metrics, strict=True)),
            'steps_per_second': rate,
        }

    if resumed:
        progress = load_training_checkpoint(files.checkpoint, learner)
        _truncate_csv(files.evaluation, progress.csv_rows)
        log(f'resuming {run_dir} at step {progress.step:,} ({progress.csv_rows} evaluations logged)')
    else:
        files.config.write_text(config.dumps() + '\n')
        with files.evaluation.open('w', newline='') as stream:
            csv.writer(stream).writerow(CSV_COLUMNS)
        progress = TrainingProgress(step=0, episodes=0, updates=0, segment=0, csv_rows=0, wall_time=0.0)
        _append_row(files.evaluation, evaluation_row(progress, [float('nan')] * len(METRICS), [], 0.0))
        progress = TrainingProgress(0, 0, 0, segment=0, csv_rows=1, wall_time=0.0)
        save_training_checkpoint(files.checkpoint, config, learner, progress)
    last = _read_last_row(files.evaluation)
    board = None
    if tensorboard is not None:
        board = TensorBoardLog(tensorboard)
        for logged in _read_rows(files.evaluation):
            board.add_scalars(int(logged['step']), logged)

    def finish(progress: TrainingProgress) -> RunSummary:
        if board is not None:
            # The last row's evaluation again (the same weights and seed, so the same episodes),
            # keeping what the row has no room for: the embedding of every state.
            result = evaluation(progress, keep_embeddings=True)
            kept = result.embeddings
            if kept is not None:
                labels = {
                    'opponent': kept.opponent_id,
                    'episode': kept.episode,
                    'step': kept.step,
                    'episode_return': result.returns[kept.episode],
                }
                board.add_embedding(progress.step, kept.mean, labels)
            board.close()
        return RunSummary(progress, last[0], last[1], resumed)

    if progress.step > config.total_steps:
        log(
            f'{run_dir} was trained to step {progress.step:,}, past the {config.total_steps:,} asked for; '
            f'its agent is that of step {progress.step:,} (choose another --run-dir for a new run)'
        )
        return finish(progress)
    if progress.step >= config.total_steps:
        log(f'{run_dir} is complete at step {progress.step:,}')
        return finish(progress)

    bar = ProgressLine(config.total_steps, progress_stream) if progress_stream is not None else None
    if bar is not None:
        bar.restart(progress.step)
    step, episodes, updates, segment = progress.step, progress.episodes, progress.updates, progress.segment
    wall_time = progress.wall_time
    recent: list[float] = []
    while step < config.total_steps:
        arena_seed, noise_seed, _ = segment_seeds(config.seed, segment)
        actor.reset(arena_seed, stagger=config.stagger_steps)
        learner.generator.manual_seed(noise_seed)
        learner.restart_episodes()  # fresh episodes in every copy; also what makes resuming exact
        next_evaluation = (episodes // config.eval_every_episodes + 1) * config.eval_every_episodes
        metrics = np.zeros(len(METRICS))
        metrics_count = 0
        segment_returns: list[float] = []
        started, segment_start_step = time.perf_counter(), step
        while step < config.total_steps and episodes < next_evaluation:
            chunk = collector.collect()
            metrics += learner.update(chunk)
            metrics_count += 1
            step += chunk.action.shape[0] * chunk.action.shape[1]
            updates += 1
            episodes += len(collector.finished_returns)
            segment_returns.extend(collector.finished_returns)
            recent = (recent + collector.finished_returns)[-100:]
            if bar is not None:
                figures = {'return': float(np.mean(recent)) if recent else float('nan')}
                figures.update(
                    zip(('policy', 'value', 'entropy'), (metrics[:3] / metrics_count).tolist(), strict=True)
                )
                if learner.decoder is not None:
                    figures['vae'] = float(metrics[6] / metrics_count)
                bar.update(step, figures)
        elapsed = time.perf_counter() - started
        wall_time += elapsed
        segment += 1
        progress = TrainingProgress(step, episodes, updates, segment, progress.csv_rows + 1, wall_time)
        rate = (step - segment_start_step) / max(elapsed, 1e-9)
        row = evaluation_row(progress, (metrics / max(1, metrics_count)).tolist(), segment_returns, rate)
        _append_row(files.evaluation, row)
        if board is not None:
            board.add_scalars(step, row)
        save_training_checkpoint(files.checkpoint, config, learner, progress)
        if chosen.executable:
            save_execution_checkpoint(files.agent, learner.model)
        last = (row['eval_return_mean'], row['eval_return_ci95'])
    if bar is not None:
        bar.close()
    log(f'{run_dir}: step {step:,}, evaluation return {last[0]:.3f} +- {last[1]:.3f} (95% CI)')
    return finish(progress)


def _read_last_row(path: Path) -> tuple[float, float]:
    with path.open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    return float(rows[-1]['eval_return_mean']), float(rows[-1]['eval_return_ci95'])
