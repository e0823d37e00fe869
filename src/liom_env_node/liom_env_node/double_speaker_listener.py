"""Double speaker-listener, the reference environment: mpe2's ``simple_reference`` as in the paper.

We control ``agent_0``; the opponent is ``agent_1``. Both agents are speakers and listeners at
once: at reset the two agents and the three landmarks (red, green, blue, in that order) are placed
uniformly in [-1, 1]^2 and each agent is given a goal landmark that only the *other* agent sees.
Each agent must tell the other where to go and go where it is told.

Differences from ``mpe2.simple_reference_v3`` (from the paper, §5.1 and the design):

* messages are 5-dim one-hot (mpe2: 10);
* the goal colour is observed as a one-hot vector (mpe2: its RGB shade);
* the reward of both agents is the negative mean of the two agents' **squared** distances to their
  goals (mpe2 mixes that with each agent's own term, ``local_ratio=0.5``);
* the controlled agent also observes where the other agent is (the opponent does not);
* actions are ``MultiDiscrete([5, 5])`` = (movement, message) instead of mpe2's joint
  ``Discrete(50)`` index (translated to mpe2's ``movement + 5 * message``).

Observations (float32):

* ``agent_0`` (18): ``[vel_x, vel_y, red_dx, red_dy, green_dx, green_dy, blue_dx, blue_dy,
  other_dx, other_dy, goal_red, goal_green, goal_blue, message_0..message_4]``;
* ``agent_1`` (16): the same without ``other_dx, other_dy``.

Offsets are entity position minus own position; ``goal_*`` is the one-hot colour of the other
agent's goal; the message is what the other agent sent in the previous step (zeros at t = 0).
Movement: no-op, left (-x), right (+x), down (-y), up (+y). Episodes are truncated after 25
steps; there is no terminal state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from mpe2.simple_reference.simple_reference import ExtendedAgent, ExtendedWorld, Scenario
from numpy.typing import NDArray

from liom_env_node.particle_reference import ParticleReferenceEnv
from liom_env_node.particles import HORIZON, MESSAGE_SIZE, MOVEMENTS, check_goal_cost, goal_cost

__all__ = ['DoubleSpeakerListener', 'DoubleSpeakerListenerScenario']


def _goal_cost(agent: ExtendedAgent, cost: str) -> float:
    """Goal cost of the agent ``agent`` speaks to (its ``goal_a``): its distance to its goal landmark."""
    return float(goal_cost(agent.goal_a.state.p_pos - agent.goal_b.state.p_pos, cost))


class DoubleSpeakerListenerScenario(Scenario):  # type: ignore[misc]  # mpe2 ships no type information
    """mpe2's ``simple_reference`` with the paper's message size, observations and shared reward.

    In mpe2, agent i's ``goal_b`` is the landmark the *other* agent (its ``goal_a``) must reach,
    which is why each agent observes ``goal_b``'s colour.
    """

    def __init__(self, cost: str = 'squared') -> None:
        super().__init__()
        self.cost = check_goal_cost(cost)

    def make_world(self) -> ExtendedWorld:
        """Build mpe2's world with a 5-dim communication channel."""
        world = super().make_world()
        world.dim_c = MESSAGE_SIZE
        return world

    def reward(self, agent: ExtendedAgent, world: ExtendedWorld) -> float:
        """Return minus the mean goal cost (squared or Euclidean distance) of the two agents."""
        return -float(np.mean([_goal_cost(speaker, self.cost) for speaker in world.agents]))

    def observation(self, agent: ExtendedAgent, world: ExtendedWorld) -> NDArray[np.float64]:
        """Return the layout in the module docstring; only ``agent_0`` sees the other agent."""
        other = world.agents[1] if agent is world.agents[0] else world.agents[0]
        parts = [agent.state.p_vel]
        parts += [landmark.state.p_pos - agent.state.p_pos for landmark in world.landmarks]
        if agent is world.agents[0]:
            parts.append(other.state.p_pos - agent.state.p_pos)
        colour = np.zeros(len(world.landmarks))
        colour[world.landmarks.index(agent.goal_b)] = 1.0
        parts += [colour, other.state.c]
        return np.concatenate(parts)


class DoubleSpeakerListener(ParticleReferenceEnv):
    """Reference double speaker-listener as a PettingZoo ``ParallelEnv`` (agents ``agent_0``, ``agent_1``)."""

    controlled_agent = 'agent_0'
    opponent_agent = 'agent_1'

    def __init__(self, max_cycles: int = HORIZON, cost: str = 'squared', integration: str = 'mpe2') -> None:
        super().__init__(
            DoubleSpeakerListenerScenario(cost), 'double_speaker_listener_v0', max_cycles, integration
        )
        self._action_space = spaces.MultiDiscrete([len(MOVEMENTS), MESSAGE_SIZE])

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """Return ``MultiDiscrete([5, 5])``: (movement, message)."""
        if agent not in self.possible_agents:
            msg = f'unknown agent {agent!r}: agents are {self.possible_agents}'
            raise KeyError(msg)
        return self._action_space

    def _to_mpe_action(self, agent: str, action: Any) -> int:
        movement, message = (int(v) for v in np.asarray(action))
        return movement + len(MOVEMENTS) * message

    def _goals(self) -> list[int]:
        world = self._raw.world
        # Agent i must reach the landmark the other agent holds as goal_b.
        return [world.landmarks.index(world.agents[1].goal_b), world.landmarks.index(world.agents[0].goal_b)]

    def _set_goals(self, goals: list[int]) -> None:
        world = self._raw.world
        for i, speaker in enumerate(world.agents):
            other = 1 - i
            speaker.goal_a = world.agents[other]
            speaker.goal_b = world.landmarks[goals[other]]
