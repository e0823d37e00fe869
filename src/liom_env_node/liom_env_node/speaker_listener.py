"""Speaker-listener, the reference environment: mpe2's scenario changed where the paper differs.

We control the **listener** (``listener_0``); the opponent is the **speaker** (``speaker_0``).

At reset the listener and the three landmarks (red, green, blue, in that order) are placed
uniformly in [-1, 1]^2 and one landmark is drawn as the goal. The speaker sees the goal's colour
and sends a message; the listener sees where the landmarks are and the message, but not the goal.

Differences from ``mpe2.simple_speaker_listener_v4`` (all from the paper, §5.1):

* messages are 5-dim one-hot (mpe2: 3), so the speaker acts in ``Discrete(5)``;
* the speaker observes the goal colour as a one-hot vector (mpe2: its RGB shade).

The reward is mpe2's (and the authors' code's): the negative **squared** distance listener→goal;
``cost='euclidean'`` makes it the distance itself, as the paper's §5.1 words it.

Observations (float32):

* listener (13): ``[vel_x, vel_y, red_dx, red_dy, green_dx, green_dy, blue_dx, blue_dy,
  message_0..message_4]`` where ``*_dx, *_dy`` is landmark position minus listener position and
  the message is the one the speaker sent in the previous step (zeros at t = 0);
* speaker (3): ``[red, green, blue]`` one-hot of the goal colour.

Actions: listener ``Discrete(5)`` = no-op, left (-x), right (+x), down (-y), up (+y); speaker
``Discrete(5)`` = index of the message it sends. Both agents receive the same reward. Episodes are
truncated after 25 steps; there is no terminal state.
"""

from __future__ import annotations

import numpy as np
from mpe2.simple_speaker_listener.simple_speaker_listener import ExtendedAgent, ExtendedWorld, Scenario
from numpy.typing import NDArray

from liom_env_node.particle_reference import ParticleReferenceEnv
from liom_env_node.particles import HORIZON, MESSAGE_SIZE, check_goal_cost, goal_cost

__all__ = ['SpeakerListener', 'SpeakerListenerScenario']


class SpeakerListenerScenario(Scenario):  # type: ignore[misc]  # mpe2 ships no type information
    """mpe2's speaker-listener scenario with the paper's message size and speaker view."""

    def __init__(self, cost: str = 'squared') -> None:
        super().__init__()
        self.cost = check_goal_cost(cost)

    def make_world(self) -> ExtendedWorld:
        """Build mpe2's world with a 5-dim communication channel."""
        world = super().make_world()
        world.dim_c = MESSAGE_SIZE
        return world

    def reward(self, agent: ExtendedAgent, world: ExtendedWorld) -> float:
        """Return minus the goal cost (squared or Euclidean distance) of the listener to the goal."""
        speaker = world.agents[0]
        return -float(goal_cost(speaker.goal_a.state.p_pos - speaker.goal_b.state.p_pos, self.cost))

    def observation(self, agent: ExtendedAgent, world: ExtendedWorld) -> NDArray[np.float64]:
        """Return the speaker's one-hot goal colour, or mpe2's listener observation."""
        if not agent.movable:
            colour = np.zeros(len(world.landmarks))
            colour[world.landmarks.index(agent.goal_b)] = 1.0
            return colour
        observation: NDArray[np.float64] = super().observation(agent, world)
        return observation


class SpeakerListener(ParticleReferenceEnv):
    """Reference speaker-listener as a PettingZoo ``ParallelEnv`` (agents ``speaker_0``, ``listener_0``)."""

    controlled_agent = 'listener_0'
    opponent_agent = 'speaker_0'

    def __init__(self, max_cycles: int = HORIZON, cost: str = 'squared', integration: str = 'mpe2') -> None:
        super().__init__(SpeakerListenerScenario(cost), 'speaker_listener_v0', max_cycles, integration)

    def _goals(self) -> list[int]:
        speaker = self._raw.world.agents[0]
        goal = self._raw.world.landmarks.index(speaker.goal_b)
        return [goal, goal]

    def _set_goals(self, goals: list[int]) -> None:
        world = self._raw.world
        world.agents[0].goal_a = world.agents[1]
        world.agents[0].goal_b = world.landmarks[goals[1]]
