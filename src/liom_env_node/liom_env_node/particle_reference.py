"""Common PettingZoo face of the reference particle environments, which run mpe2's own simulation.

The reference environments are the ground truth the batched implementations are tested against:
they step mpe2's ``SimpleEnv`` and ``World`` unchanged and only swap in scenarios where the paper
differs from mpe2 (see :mod:`liom_env_node.speaker_listener` and
:mod:`liom_env_node.double_speaker_listener`). With ``integration='mpe'`` the world's physics
step is replaced by the original multi-agent particle environments' order (damp, accelerate,
then move with the new velocity), the only change the ``*_mpe`` variants make.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from mpe2._mpe_utils.core import World
from mpe2._mpe_utils.scenario import BaseScenario
from mpe2._mpe_utils.simple_env import SimpleEnv
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import aec_to_parallel
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from liom_env_node.actions import check_agent_actions
from liom_env_node.particles import HORIZON, MESSAGE_SIZE, ParticleState, check_integration

__all__ = ['ParticleReferenceEnv']


class _OriginalIntegration:
    """The physics step of the original ``multiagent`` package, for one mpe2 ``World``.

    Velocity is damped and accelerated first and the position moves with the new velocity; mpe2
    moves with the old one first. Speed limits apply as mpe2 applies them, before the move here
    as in the original.
    """

    def __init__(self, world: World) -> None:
        self._world = world

    def __call__(self, p_force: list[NDArray[np.float64] | float | None]) -> None:
        world = self._world
        for entity, force in zip(world.entities, p_force, strict=True):
            if not entity.movable:
                continue
            entity.state.p_vel = entity.state.p_vel * (1 - world.damping)
            if force is not None:
                entity.state.p_vel += (force / entity.mass) * world.dt
            if entity.max_speed is not None:
                speed = float(np.hypot(entity.state.p_vel[0], entity.state.p_vel[1]))
                if speed > entity.max_speed:
                    entity.state.p_vel = entity.state.p_vel / speed * entity.max_speed
            entity.state.p_pos += entity.state.p_vel * world.dt


class ParticleReferenceEnv(ParallelEnv[str, NDArray[np.float32], Any]):
    """A PettingZoo ``ParallelEnv`` over an mpe2 scenario, with action checks and state access.

    Subclasses give the scenario, the controlled and opponent agents, and how the public action
    of an agent maps to mpe2's discrete action index.
    """

    controlled_agent: str
    opponent_agent: str

    def __init__(
        self, scenario: BaseScenario, name: str, max_cycles: int = HORIZON, integration: str = 'mpe2'
    ) -> None:
        world = scenario.make_world()
        if check_integration(integration) == 'mpe':
            world.integrate_state = _OriginalIntegration(world)
        self._scenario = scenario
        self._raw = SimpleEnv(scenario=scenario, world=world, max_cycles=max_cycles)
        self._parallel = aec_to_parallel(OrderEnforcingWrapper(self._raw))
        self.metadata = {'name': name, 'render_modes': [], 'is_parallelizable': True}
        self.possible_agents = list(self._raw.possible_agents)
        self.agents = []
        self.render_mode = None

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """Return the observation space of ``agent``."""
        space: spaces.Space[Any] = self._raw.observation_space(agent)
        return space

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """Return the action space of ``agent``."""
        space: spaces.Space[Any] = self._raw.action_space(agent)
        return space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        """Start an episode; the same ``seed`` gives the same episode."""
        observations, infos = self._parallel.reset(seed=seed, options=options)
        self.agents = list(self._parallel.agents)
        return observations, infos

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, NDArray[np.float32]],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, Any],
    ]:
        """Step with one action per live agent.

        Raises:
            ValueError: An agent's action is missing, has the wrong shape or lies outside its space,
                or an action names an agent not in play.
        """
        check_agent_actions(self.agents, actions, self.action_space)
        inner = {agent: self._to_mpe_action(agent, actions[agent]) for agent in self.agents}
        result = self._parallel.step(inner)
        self.agents = list(self._parallel.agents)
        return result

    def _to_mpe_action(self, agent: str, action: Any) -> int:
        """Translate a checked public action into mpe2's discrete action index."""
        return int(action)

    def close(self) -> None:
        """Release nothing: the reference environments render nothing."""

    def get_state(self) -> ParticleState:
        """Export the simulation state as a batch of one copy."""
        world = self._raw.world
        return ParticleState(
            agent_position=np.stack([a.state.p_pos for a in world.agents])[None].copy(),
            agent_velocity=np.stack([a.state.p_vel for a in world.agents])[None].copy(),
            landmark_position=np.stack([lm.state.p_pos for lm in world.landmarks])[None].copy(),
            message=np.stack([a.state.c for a in world.agents])[None].astype(np.float64),
            goal=np.asarray([self._goals()], dtype=np.int64),
            step=np.asarray([self._raw.steps], dtype=np.int64),
        )

    def set_state(self, state: ParticleState) -> None:
        """Load a one-copy state; the episode continues from its step count.

        Raises:
            ValueError: The state holds more than one copy or has the wrong shapes.
        """
        world = self._raw.world
        expected = (1, len(world.agents), 2)
        if state.agent_position.shape != expected or state.message.shape[-1] != MESSAGE_SIZE:
            shape = state.agent_position.shape
            msg = f'state of shape {shape} does not fit this environment: expected {expected}'
            raise ValueError(msg)
        # A reset puts the PettingZoo bookkeeping (agent order, flags) in a clean state first.
        self.reset()
        for i, agent in enumerate(world.agents):
            agent.state.p_pos = state.agent_position[0, i].copy()
            agent.state.p_vel = state.agent_velocity[0, i].copy()
            agent.state.c = state.message[0, i].copy()
        for i, landmark in enumerate(world.landmarks):
            landmark.state.p_pos = state.landmark_position[0, i].copy()
        self._set_goals([int(g) for g in state.goal[0]])
        self._raw.steps = int(state.step[0])

    def _goals(self) -> list[int]:
        """Return the landmark index each agent must reach."""
        raise NotImplementedError

    def _set_goals(self, goals: list[int]) -> None:
        """Make each agent's goal the given landmark."""
        raise NotImplementedError
