"""Lead: how much level-based foraging's returns depend on the agents' sight.

The paper's text gives sight 4 (this project's setting); the authors' public LBF code makes
``Foraging-20x20-2p-4f-v0``, which lbforaging registers with sight equal to the field size. This
plays pairs of the shipped opponents against each other in the reference environment (lbforaging
itself) at a given sight, and prints each pair's team return (both food shares) with a 95% CI.
The RL-trained opponents were trained at sight 4 and are out of their distribution at any other
sight.

Usage: ``.venv/bin/python results/lbf_sight.py SIGHT EPISODES``
"""

from __future__ import annotations

import sys

import numpy as np

from liom_env_node.environments import builtin_environment
from liom_env_node.foraging import LevelBasedForaging

PAIRS = ((0, 0), (2, 2), (4, 5), (6, 7), (8, 9), (0, 6))
"""Opponent ids: H1 with H1, H3 with H3, the three trained pairs, and H1 with a trained policy."""


def team_returns(sight: int, first: int, second: int, episodes: int) -> np.ndarray:
    """Team return of ``episodes`` episodes of opponents ``first`` and ``second`` at ``sight``."""
    spec = builtin_environment('level_based_foraging')
    members = spec.make_opponents().members
    policies = members[first].policy, members[second].policy
    rng = np.random.default_rng(0)
    totals = np.zeros(episodes)
    for episode in range(episodes):
        env = LevelBasedForaging(sight=sight)
        observations, _ = env.reset(seed=episode)
        agents = (env.controlled_agent, env.opponent_agent)
        states = [policy.initial_state(1) for policy in policies]
        done = False
        while not done:
            actions = {}
            for k, (agent, policy) in enumerate(zip(agents, policies, strict=True)):
                action, states[k] = policy.act(observations[agent][None].astype(np.float32), states[k], rng)
                actions[agent] = int(action[0, 0])
            observations, rewards, terminated, truncated, _ = env.step(actions)
            totals[episode] += sum(rewards.values())
            done = any(terminated.values()) or any(truncated.values())
    return totals


def main() -> None:
    """Print one line per pair."""
    sight, episodes = int(sys.argv[1]), int(sys.argv[2])
    names = [member.name for member in builtin_environment('level_based_foraging').make_opponents().members]
    for first, second in PAIRS:
        totals = team_returns(sight, first, second, episodes)
        half = 1.96 * totals.std(ddof=1) / np.sqrt(episodes)
        print(
            f'sight {sight}: {names[first]} + {names[second]}: team return {totals.mean():.3f} +- {half:.3f}'
        )


if __name__ == '__main__':
    main()
