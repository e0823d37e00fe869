"""The paper's evaluation protocol (§5.2).

Episodes against opponents drawn uniformly from the set, the embedding mean fed to the policy,
actions sampled from the stochastic policy, no learning.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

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
    'evaluate_actor',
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
    log_variance: NDArray[np.float32]
    """log sigma^2(z_t), (states, latent_dim): with :attr:`mean`, the posterior q(z_t | tau)."""
    opponent_observation: NDArray[np.float32]
    """o-1 the opponent acted on at that state, (states, opponent_observation_dim)."""
    opponent_action: NDArray[np.int64]
    """a-1 the opponent took there, (states, components)."""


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
    return evaluate_actor(ArenaActor(arena, model, method, greedy=greedy), seed, keep_embeddings)


def evaluate_actor(actor: ArenaActor, seed: int, keep_embeddings: bool = False) -> Evaluation:
    """:func:`evaluate` with the actor given: one episode in every copy of ``actor.arena``.

    For callers that change how the actor or its arena act (the decoder playing the opponent).
    """
    actor.reset(seed)
    copies = actor.arena.copies
    returns = np.zeros(copies)
    opponent_ids = np.zeros(copies, np.int64)
    opponent_returns = np.zeros(copies)
    finished = np.zeros(copies, np.bool_)
    entropy_sum, deterministic_sum, states = 0.0, 0.0, 0
    kept: list[EvaluationEmbeddings] = []
    while not finished.all():
        acted = actor.step()
        live = ~finished
        out = acted.acting
        if keep_embeddings and out.mean is not None and out.log_variance is not None:
            kept.append(
                EvaluationEmbeddings(
                    mean=out.mean[live],
                    episode=np.flatnonzero(live),
                    step=np.full(int(live.sum()), len(kept)),
                    opponent_id=acted.arena.opponent_id[live],
                    log_variance=out.log_variance[live],
                    opponent_observation=acted.opponent_observation[live],
                    opponent_action=acted.arena.opponent_action[live],
                )
            )
        entropy, deterministic = policy_entropy_and_determinism(out.logits[live], actor.action_sizes)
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
            **{
                f.name: np.concatenate([getattr(k, f.name) for k in kept])
                for f in fields(EvaluationEmbeddings)
            }
        )
    return Evaluation(
        returns,
        opponent_ids,
        opponent_returns,
        entropy_sum / states,
        deterministic_sum / states,
        embeddings,
    )
