"""How good and how different the RL-trained opponents are: the figures the shipped weights are held to.

* :func:`member_comparisons`: each trained member with its partner (both seat orders) against
  the same pair with that member's learned part replaced by random actions (random navigation
  with its own messages in double speaker-listener, random play in LBF).
* :func:`action_distances`: total-variation distance between the action distributions of every
  two members of an opponent set on the same observations (deterministic heuristics count as a
  point mass on their action).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_env_node.environments import builtin_environment
from liom_env_node.foraging_heuristics import ForagingHeuristics, heuristic_rules
from liom_env_node.trained_policies import PolicyWeights, TrainedPolicies
from liom_trainer.opponent_training import (
    deployed_family,
    evaluate_pair,
    pair_baselines,
    pair_plan,
    team_return,
)
from liom_trainer.statistics import confidence_interval

__all__ = ['MemberComparison', 'action_distances', 'member_comparisons', 'policy_probabilities']

Array = NDArray[np.float32]


@dataclass(frozen=True)
class MemberComparison:
    """A trained member's pair return, and the same pair with that member acting at random."""

    member: int
    partner: int
    trained: NDArray[np.float64]
    """Team return per episode with both trained."""
    random: NDArray[np.float64]
    """Team return per episode with ``member``'s learned part random."""

    @property
    def margin(self) -> float:
        """Mean trained minus mean random."""
        return float(self.trained.mean() - self.random.mean())

    @property
    def separated(self) -> bool:
        """The two 95% confidence intervals do not overlap (trained above)."""
        low = self.trained.mean() - confidence_interval(self.trained)
        high = self.random.mean() + confidence_interval(self.random)
        return bool(low > high)


def member_comparisons(
    env: str, weights: PolicyWeights, episodes: int, seed: int, opponent_set: str = 'training'
) -> list[MemberComparison]:
    """Compare every trained member with its random stand-in, ``episodes`` episodes per seat order.

    ``weights`` holds the members of ``opponent_set``'s pairs in :attr:`PairPlan.members` order.
    """
    spec = builtin_environment(env)
    plan = pair_plan(env, opponent_set)
    out = []
    for index, (first, second) in enumerate(plan.pairs):
        members = (first, second)
        family = deployed_family(env, weights.select([2 * index, 2 * index + 1]), members, opponent_set)
        random = pair_baselines(env, members, opponent_set)
        trained = team_return(env, evaluate_pair(spec, family.member(0), family.member(1), episodes, seed))
        for slot, member in enumerate(members):
            other = 1 - slot
            policies = [random.member(slot) if k == slot else family.member(k) for k in (0, 1)]
            random_return = team_return(env, evaluate_pair(spec, policies[0], policies[1], episodes, seed))
            out.append(MemberComparison(member, members[other], trained, random_return))
    return out


def policy_probabilities(weights: PolicyWeights, observations: Array) -> NDArray[np.float64]:
    """Each member's action probabilities on each observation, (members, observations, actions).

    Single-component action spaces only (LBF).
    """
    family = TrainedPolicies(weights)
    out = []
    for member in range(weights.members):
        logits = family.logits(np.full(observations.shape[0], member, dtype=np.int64), observations).astype(
            np.float64
        )
        logits -= logits.max(axis=1, keepdims=True)
        probabilities = np.exp(logits)
        out.append(probabilities / probabilities.sum(axis=1, keepdims=True))
    return np.stack(out)


def action_distances(
    weights: PolicyWeights, observations: Array, relative: bool = False, opponent_set: str = 'training'
) -> NDArray[np.float64]:
    """Mean total-variation distance between every two LBF opponents of a set on ``observations``.

    The set's heuristics come first (a point mass on the action they choose; H1-H4 for the
    training set, H5-H6 for the held-out one), then the trained members of ``weights``;
    ``relative``: the observations are relative to the observer.
    """
    heuristics = ForagingHeuristics(heuristic_rules(opponent_set), relative=relative)
    rows = observations.shape[0]
    state = heuristics.initial_state(rows)
    rng = np.random.default_rng(0)
    sizes = weights.action_sizes[0]
    distributions = []
    for rule in range(len(heuristics.rules)):
        chosen, _ = heuristics.act_as(np.full(rows, rule, dtype=np.int64), observations, state, rng)
        distributions.append(np.eye(sizes)[chosen[:, 0]])
    distributions.extend(policy_probabilities(weights, observations))
    stacked = np.stack(distributions)
    count = stacked.shape[0]
    distance = np.zeros((count, count))
    for a in range(count):
        for b in range(count):
            distance[a, b] = 0.5 * np.abs(stacked[a] - stacked[b]).sum(axis=1).mean()
    return distance
