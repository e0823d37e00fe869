"""The paper's analyses of a trained opponent model (§5.3-5.4), computed from checkpoints.

* Fig. 3: mu(z) at the 20th step of each episode, on its first two principal components, with
  a linear probe of the opponent's id and private colour from mu(z) (:func:`embedding_probes`);
* Fig. 4: how far mu(z_t) is from mu(z_25) along an episode (:func:`convergence_distances`);
* Fig. 5: how often the decoder's most probable opponent action, given a sampled z at the 20th
  step and the opponent's observation, is the action the opponent took (:func:`decoder_accuracy`);
* Table 1: the opponent's return when the decoder acts for it (:mod:`~liom_trainer.decoder_opponent`).

Steps are counted from 1 as the paper counts them: the 20th step is the state an episode's
encoder has read 20 inputs at. Episodes that end earlier (foraging can) have no 20th step and
are left out, and the outputs say how many were kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from liom_trainer.decoder import OpponentDecoder
from liom_trainer.evaluation import EvaluationEmbeddings
from liom_trainer.linear_probe import ProbeScore, linear_probe

__all__ = [
    'LAST_STEP',
    'PAPER_STEP',
    'EmbeddingProbes',
    'convergence_distances',
    'decoder_accuracy',
    'embedding_probes',
    'private_labels',
    'states_at',
]

PAPER_STEP = 20
"""The step of the episode the paper shows embeddings and decoder accuracy at."""
LAST_STEP = 25
"""The step Fig. 4 measures distances to (the particle tasks' last)."""


def states_at(embeddings: EvaluationEmbeddings, step: int) -> NDArray[np.int64]:
    """Rows of ``embeddings`` at the ``step``-th step (from 1) of their episode, by episode.

    Raises:
        ValueError: ``step`` is below 1, or no episode lasted ``step`` steps.
    """
    if step < 1:
        msg = f'steps are counted from 1, got {step}'
        raise ValueError(msg)
    rows = np.flatnonzero(embeddings.step == step - 1)
    if rows.size == 0:
        msg = f'no episode lasted {step} steps (the longest lasted {int(embeddings.step.max()) + 1})'
        raise ValueError(msg)
    ordered: NDArray[np.int64] = rows[np.argsort(embeddings.episode[rows], kind='stable')]
    return ordered


def private_labels(embeddings: EvaluationEmbeddings, columns: tuple[int, ...]) -> NDArray[np.int64]:
    """What only the opponent saw at each state: the index of the one-hot ``columns`` of o-1.

    Raises:
        ValueError: Those columns are not one-hot in some row.
    """
    part = embeddings.opponent_observation[:, list(columns)]
    if not np.all((part == 0) | (part == 1)) or not np.all(part.sum(axis=1) == 1):
        msg = f"columns {list(columns)} of the opponent's observation are not one-hot"
        raise ValueError(msg)
    labels: NDArray[np.int64] = part.argmax(axis=1).astype(np.int64)
    return labels


@dataclass(frozen=True)
class EmbeddingProbes:
    """Linear probes of mu(z) at one step: the opponent's id, and its private label if it has one."""

    opponent_id: ProbeScore
    private: ProbeScore | None


def embedding_probes(
    embeddings: EvaluationEmbeddings,
    step: int = PAPER_STEP,
    private_columns: tuple[int, ...] | None = None,
    seed: int = 0,
) -> EmbeddingProbes:
    """Probe mu(z_step) for the opponent's id and (given ``private_columns``) its private label.

    Raises:
        ValueError: As :func:`states_at`, :func:`private_labels` and
            :func:`~liom_trainer.linear_probe.linear_probe`.
    """
    rows = states_at(embeddings, step)
    mean = embeddings.mean[rows]
    private = None
    if private_columns is not None:
        labels = private_labels(embeddings, private_columns)[rows]
        private = linear_probe(mean, labels, seed=seed)
    return EmbeddingProbes(linear_probe(mean, embeddings.opponent_id[rows], seed=seed), private)


def convergence_distances(embeddings: EvaluationEmbeddings, last: int = LAST_STEP) -> NDArray[np.float64]:
    """||mu(z_t) - mu(z_last)|| for t = 1..last, one row per episode that lasted ``last`` steps.

    Returns:
        (episodes, last) distances; column ``t - 1`` is step t (the last column is 0).

    Raises:
        ValueError: As :func:`states_at`.
    """
    final = states_at(embeddings, last)
    episodes = embeddings.episode[final]
    distances = np.zeros((len(episodes), last))
    position = {int(e): i for i, e in enumerate(episodes)}
    for t in range(1, last + 1):
        rows = np.flatnonzero((embeddings.step == t - 1) & np.isin(embeddings.episode, episodes))
        index = np.array([position[int(e)] for e in embeddings.episode[rows]], np.int64)
        gap = embeddings.mean[rows].astype(np.float64) - embeddings.mean[final[index]]
        distances[index, t - 1] = np.linalg.norm(gap, axis=1)
    return distances


def decoder_accuracy(
    embeddings: EvaluationEmbeddings,
    decoder: OpponentDecoder,
    step: int = PAPER_STEP,
    seed: int = 0,
) -> tuple[float, NDArray[np.float64]]:
    """How often the decoder names the opponent's action at the ``step``-th step.

    z is sampled from q(z_step | tau) (``seed``), the decoder's most probable action per component
    given (o-1, z) is compared with the action the opponent took.

    Returns:
        The share of states where every component matches, and the share per component.

    Raises:
        ValueError: As :func:`states_at`.
    """
    rows = states_at(embeddings, step)
    mean, log_variance = embeddings.mean[rows], embeddings.log_variance[rows]
    noise = np.random.default_rng(seed).standard_normal(mean.shape).astype(np.float32)
    z = mean + np.exp(0.5 * log_variance) * noise
    observation = torch.from_numpy(np.ascontiguousarray(embeddings.opponent_observation[rows]))
    with torch.no_grad():
        predicted = decoder.action(observation, torch.from_numpy(z)).mode().numpy()
    match = predicted == embeddings.opponent_action[rows]
    return float(match.all(axis=1).mean()), match.mean(axis=0).astype(np.float64)
