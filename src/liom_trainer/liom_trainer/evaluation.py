"""The paper's evaluation protocol (§5.2).

Episodes against opponents drawn uniformly from the set, the embedding mean fed to the policy,
actions sampled from the stochastic policy, no learning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel
from liom_env_node.arena import Arena
from liom_trainer.methods import Method
from liom_trainer.rollout import ArenaActor
from liom_trainer.statistics import confidence_interval

__all__ = [
    'DETERMINISTIC_PROBABILITY',
    'Evaluation',
    'EvaluationEmbeddings',
    'evaluate',
    'policy_entropy_and_determinism',
]

DETERMINISTIC_PROBABILITY = 0.99
"""A state is played deterministically when one action has more than this probability."""


def policy_entropy_and_determinism(
    logits: NDArray[np.float32], sizes: tuple[int, ...]
) -> tuple[float, float]:
    """Mean entropy and share of deterministic rows of a batch of policy logits.

    The entropy is summed over action components; a row is deterministic when every component
    puts more than :data:`DETERMINISTIC_PROBABILITY` on one action.
    """
    entropy = np.zeros(len(logits))
    deterministic = np.ones(len(logits), np.bool_)
    offset = 0
    for size in sizes:
        part = logits[:, offset : offset + size].astype(np.float64)
        log_p = part - part.max(axis=1, keepdims=True)
        log_p -= np.log(np.exp(log_p).sum(axis=1, keepdims=True))
        p = np.exp(log_p)
        entropy -= (p * log_p).sum(axis=1)
        deterministic &= p.max(axis=1) > DETERMINISTIC_PROBABILITY
        offset += size
    return float(entropy.mean()), float(deterministic.mean())


@dataclass(frozen=True)
class EvaluationEmbeddings:
    """mu(z_t) at every state an evaluation visited, and where each was: one row per state."""

    mean: NDArray[np.float32]
    """(states, latent_dim)."""
    episode: NDArray[np.int64]
    """The episode of each state (the evaluation plays episode k in copy k)."""
    step: NDArray[np.int64]
    """Its step t within the episode, from 0."""
    opponent_id: NDArray[np.int64]
    """The opponent that played the episode."""


@dataclass(frozen=True)
class Evaluation:
    """Returns of one evaluation, one entry per episode."""

    returns: NDArray[np.float64]
    opponent_ids: NDArray[np.int64]
    opponent_returns: NDArray[np.float64]
    """The opponent's own return in the same episodes (the paper's Table 1 reports it)."""
    entropy: float
    """Mean policy entropy over every state the evaluation visited."""
    deterministic_share: float
    """Share of those states on which the policy is deterministic (see :data:`DETERMINISTIC_PROBABILITY`)."""
    embeddings: EvaluationEmbeddings | None = None
    """The embedding means, when asked for and the model has an encoder."""

    @property
    def mean(self) -> float:
        """Mean episodic return."""
        return float(self.returns.mean())

    @property
    def ci95(self) -> float:
        """Half-width of its 95% confidence interval."""
        return float(confidence_interval(self.returns))


def evaluate(
    arena: Arena,
    model: AgentModel,
    method: Method,
    seed: int,
    keep_embeddings: bool = False,
    greedy: bool = False,
) -> Evaluation:
    """Play one episode in every copy of ``arena`` (so ``arena.copies`` episodes) and report them.

    The arena is reset with ``seed`` (environments, opponent draws and action sampling), so the
    same weights and seed give the same evaluation. ``keep_embeddings`` keeps mu(z_t) of every
    state visited (:attr:`Evaluation.embeddings`; ``None`` for a model without an encoder).
    ``greedy`` plays each state's most probable action instead of sampling (the paper samples).
    """
    actor = ArenaActor(arena, model, method, greedy=greedy)
    actor.reset(seed)
    copies = arena.copies
    returns = np.zeros(copies)
    opponent_ids = np.zeros(copies, np.int64)
    opponent_returns = np.zeros(copies)
    finished = np.zeros(copies, np.bool_)
    entropy_sum, deterministic_sum, states = 0.0, 0.0, 0
    kept: list[tuple[NDArray[np.float32], NDArray[np.int64], NDArray[np.int64]]] = []
    while not finished.all():
        acted = actor.step()
        live = ~finished
        if keep_embeddings and acted.acting.mean is not None:
            kept.append((acted.acting.mean[live], np.flatnonzero(live), acted.arena.opponent_id[live]))
        entropy, deterministic = policy_entropy_and_determinism(
            acted.acting.logits[live], model.config.action_sizes
        )
        count = int(live.sum())
        entropy_sum += entropy * count
        deterministic_sum += deterministic * count
        states += count
        result = acted.arena.result
        first = result.done & ~finished
        returns[first] = result.episode_return[first]
        opponent_ids[first] = acted.arena.opponent_id[first]
        opponent_returns[first] = result.opponent_episode_return[first]
        finished |= result.done
    embeddings = None
    if kept:  # one entry per step, the same step in every copy (all episodes start together)
        embeddings = EvaluationEmbeddings(
            mean=np.concatenate([mean for mean, _, _ in kept]),
            episode=np.concatenate([episode for _, episode, _ in kept]),
            step=np.concatenate([np.full(len(episode), t) for t, (_, episode, _) in enumerate(kept)]),
            opponent_id=np.concatenate([opponent for _, _, opponent in kept]),
        )
    return Evaluation(
        returns,
        opponent_ids,
        opponent_returns,
        entropy_sum / states,
        deterministic_sum / states,
        embeddings,
    )
