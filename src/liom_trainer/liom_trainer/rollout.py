"""The in-process data source: the controlled agent acting in an :class:`Arena`, chunk by chunk.

:class:`ArenaActor` carries what acting needs between steps (the encoder state, the previous
action and reward, all reset at each copy's episode start) and samples from the stochastic policy
on [o1, mu(z)] (paper §5.2: the mean is used, the action is sampled). It evaluates the model with
:class:`~liom_agent_node.inference.NumpyActing`, on the live weights. :class:`RolloutCollector`
stacks T of its steps into a :class:`~liom_trainer.learner.Chunk` for the learner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.encoder import EncoderState
from liom_agent_node.inference import ActingOutput, NumpyActing, one_hot_codes, reset_rows
from liom_env_node.arena import Arena, ArenaStep
from liom_env_node.vector import BatchStep
from liom_msgs_py.actions import sample_actions
from liom_trainer.gradients import record_acting
from liom_trainer.learner import Chunk
from liom_trainer.methods import Method
from liom_trainer.time_major import stack_steps

__all__ = ['ActingStep', 'ArenaActor', 'RolloutCollector', 'encoder_input_dim']

_NOISE_BLOCK = 64
"""Steps of sampling noise drawn at once."""

Array = NDArray[np.float32]


def encoder_input_dim(
    method: Method,
    observation_dim: int,
    action_sizes: tuple[int, ...],
    opponent_observation_dim: int,
    opponent_action_sizes: tuple[int, ...],
) -> int:
    """Width of the method's per-step encoder input (0 without an opponent model)."""
    if method.privileged:
        return opponent_observation_dim + sum(opponent_action_sizes)
    if method.local_inputs is not None:
        return method.local_inputs.dim(observation_dim, action_sizes)
    return 0


@dataclass(frozen=True)
class ActingStep:
    """What the actor saw and did at one step of every copy."""

    encoder_input: Array | None
    observation: Array
    episode_start: NDArray[np.bool_]
    opponent_observation: Array
    action: NDArray[np.int64]
    acting: ActingOutput
    arena: ArenaStep
    done: NDArray[np.bool_]
    """The episode of each copy ended with this step: it finished, or the actor cut it (stagger)."""
    truncation_value: Array
    """V(final observation) where the episode was truncated (time limit or cut), else 0."""
    truncated: NDArray[np.bool_]
    """The episode was truncated here and is bootstrapped from ``truncation_value``."""


class ArenaActor:
    """Acts for the controlled agent in every copy of an arena."""

    def __init__(
        self,
        arena: Arena,
        model: AgentModel,
        method: Method,
        bootstrap_truncated: bool = False,
        greedy: bool = False,
    ) -> None:
        self.arena = arena
        self.model = model
        self.method = method
        self.bootstrap_truncated = bootstrap_truncated
        """Compute V(final observation) of truncated episodes (the learner bootstraps from it)."""
        self.greedy = greedy
        """Take each component's most probable action instead of sampling (never while training)."""
        self.rng = np.random.default_rng()
        self.acting = NumpyActing(model)
        self.copies = arena.copies
        spaces = arena.env.spaces
        self.action_sizes = spaces.controlled_action_sizes
        self.opponent_action_sizes = spaces.opponent_action_sizes
        sees_id = method.sees_opponent_id
        self._opponent_ids = np.eye(len(arena.opponents), dtype=np.float32) if sees_id else None
        self._observation = self._policy_observation(
            np.zeros((self.copies, spaces.controlled_observation_dim), np.float32), arena.opponent_id
        )
        self._opponent_observation = np.zeros((self.copies, spaces.opponent_observation_dim), np.float32)
        self._previous_action = np.zeros((self.copies, sum(self.action_sizes)), np.float32)
        self._previous_reward = np.zeros(self.copies, np.float32)
        self._previous_opponent_action = np.zeros((self.copies, sum(self.opponent_action_sizes)), np.float32)
        self._episode_start = np.ones(self.copies, np.bool_)
        self.state = self.acting.initial_state(self.copies)
        self._noise = np.empty((0, self.copies, sum(self.action_sizes)), np.float32)
        self._noise_used = 0
        self._cut_at = np.zeros(self.copies, np.int64)
        self._first_steps = 0

    def reset(self, seed: int, stagger: int = 0) -> None:
        """Start every copy afresh (new episodes, new opponents, zero encoder state).

        ``seed`` seeds the arena and the action sampling, so acting from here on depends on the
        weights and ``seed`` only. With ``stagger`` > 0 the first episodes of copies 1..E-1 are cut
        after evenly spaced numbers of steps below ``stagger``, so that copies of a fixed-horizon
        environment do not all end their episodes in the same update (see :meth:`step`).
        """
        first = self.arena.reset(seed)
        self._cut_at = (np.arange(self.copies) * stagger) // self.copies
        self._first_steps = 0
        self.rng = np.random.default_rng([seed, 1])
        self._noise = self._noise[:0]
        self._noise_used = 0
        self._observation = self._policy_observation(first.observation, self.arena.opponent_id)
        self._opponent_observation = first.opponent_observation
        self._previous_action[:] = 0.0
        self._previous_reward[:] = 0.0
        self._previous_opponent_action[:] = 0.0
        self._episode_start[:] = True
        self.state = self.acting.initial_state(self.copies)

    def encoder_input(self) -> Array | None:
        """The method's encoder input for the current step."""
        return self._encoder_input(
            self._observation,
            self._opponent_observation,
            self._previous_action,
            self._previous_reward,
            self._previous_opponent_action,
        )

    def _encoder_input(
        self,
        observation: Array,
        opponent_observation: Array,
        previous_action: Array,
        previous_reward: Array,
        previous_opponent_action: Array,
    ) -> Array | None:
        if self.method.privileged:
            return np.concatenate([opponent_observation, previous_opponent_action], axis=1)
        if self.method.local_inputs is None:
            return None
        return self.method.local_inputs.build(observation, previous_action, previous_reward)

    def _policy_observation(self, observation: Array, opponent_id: NDArray[np.int64]) -> Array:
        """What the policy reads: o1, and for :attr:`Method.sees_opponent_id` the id one-hot after it."""
        if self._opponent_ids is None:
            return observation
        return np.concatenate([observation, self._opponent_ids[opponent_id]], axis=1)

    @property
    def observation(self) -> Array:
        """The policy's input of the current step: o1 (and the opponent's id, if the method sees it)."""
        return self._observation

    @property
    def episode_start(self) -> NDArray[np.bool_]:
        """Whether the current step is the first of its episode, per copy."""
        return self._episode_start

    def step(self, trace: bool = False) -> ActingStep:
        """Encode, sample a1 ~ pi(o1, mu(z)), and step the arena; ``trace`` keeps the intermediates."""
        encoder_input = self.encoder_input()
        observation, start = self._observation, self._episode_start
        acted_opponent_observation = self._opponent_observation
        if self.state is not None and start.any():
            # New arrays, not in place: the previous step's output (maybe traced) is this state.
            self.state = reset_rows(self.state, ~start[:, None])
        out = self.acting.step(encoder_input, observation, self.state, trace)
        action = sample_actions(out.logits, self._next_noise(), self.action_sizes)
        if out.hidden is not None and out.cell is not None:
            self.state = (out.hidden, out.cell)
        arena_step = self.arena.step(action)
        result = arena_step.result
        done = result.done
        # The arena has drawn the opponents of the episodes that start with this observation.
        self._observation = self._policy_observation(result.observation, self.arena.opponent_id)
        self._opponent_observation = result.opponent_observation
        if self._cut_at.any():
            # Synchronised copies of a fixed-horizon environment put every episode end into the
            # same update; that update's large value errors are then clipped to the same norm as
            # the other updates' small ones, which drags the value towards that of a never-ending
            # episode (measured on speaker-listener: V -> r / (1 - gamma), then divergence once the
            # agent moves). Cutting each copy's first episode at a different length mixes episode
            # phases in every update.
            self._first_steps += 1
            cut = (self._cut_at == self._first_steps) & ~done
            self._cut_at[done | cut] = 0
            if cut.any():
                restarted = self.arena.reset_copies(cut)
                self._observation = self._policy_observation(restarted.observation, self.arena.opponent_id)
                self._opponent_observation = restarted.opponent_observation
                done = done | cut
        truncation_value = np.zeros(self.copies, np.float32)
        truncated = (result.truncated | (done & ~result.done)) & self.bootstrap_truncated
        if truncated.any():
            truncation_value[truncated] = self._final_value(truncated, result, arena_step, action, out)
        acted = ActingStep(
            encoder_input,
            observation,
            start,
            acted_opponent_observation,
            action,
            out,
            arena_step,
            done,
            truncation_value,
            truncated,
        )
        self._previous_action = one_hot_codes(action, self.action_sizes)
        self._previous_reward = result.reward.copy()  # zeroed in place below
        if self.method.privileged:
            self._previous_opponent_action = one_hot_codes(
                arena_step.opponent_action, self.opponent_action_sizes
            )
        if done.any():
            self._previous_action[done] = 0.0
            self._previous_reward[done] = 0.0
            self._previous_opponent_action[done] = 0.0
        self._episode_start = done
        return acted

    def _final_value(
        self,
        rows: NDArray[np.bool_],
        result: BatchStep,
        arena_step: ArenaStep,
        action: NDArray[np.int64],
        out: ActingOutput,
    ) -> Array:
        """V of the last observation of the episodes in ``rows``: one more encoder step on it."""
        encoder_input = self._encoder_input(
            result.final_observation[rows],
            result.final_opponent_observation[rows],
            one_hot_codes(action[rows], self.action_sizes),
            result.reward[rows],
            one_hot_codes(arena_step.opponent_action[rows], self.opponent_action_sizes),
        )
        state = None if out.hidden is None or out.cell is None else (out.hidden[rows], out.cell[rows])
        observation = self._policy_observation(result.final_observation[rows], arena_step.opponent_id[rows])
        value: Array = self.acting.step(encoder_input, observation, state).value
        return value

    def _next_noise(self) -> Array:
        if self._noise_used == len(self._noise):
            shape = (_NOISE_BLOCK, self.copies, sum(self.action_sizes))
            # Gumbel-max sampling without the noise is the argmax of the logits.
            draw = np.zeros(shape) if self.greedy else self.rng.gumbel(size=shape)
            self._noise = draw.astype(np.float32)
            self._noise_used = 0
        self._noise_used += 1
        noise: Array = self._noise[self._noise_used - 1]
        return noise


class RolloutCollector:
    """Stacks ``steps`` acting steps of every copy into a chunk, plus finished-episode statistics.

    The chunk also carries the acting forward pass (and the model revision that computed it),
    which the update reuses instead of recomputing while the weights have not changed.
    """

    def __init__(self, actor: ArenaActor, steps: int) -> None:
        self.actor = actor
        self.steps = steps
        self.finished_returns: list[float] = []
        """Returns of the episodes that ended during the last :meth:`collect`."""

    def collect(self) -> Chunk:
        """Act ``steps`` times and return the chunk (with the step after it for bootstrapping)."""
        actor = self.actor
        initial_state = (
            None
            if actor.state is None
            else EncoderState(
                torch.from_numpy(actor.state[0].copy()), torch.from_numpy(actor.state[1].copy())
            )
        )
        encoder_inputs: list[Array] = []
        observations: list[Array] = []
        starts: list[NDArray[np.bool_]] = []
        actions: list[NDArray[np.int64]] = []
        rewards: list[Array] = []
        dones: list[NDArray[np.bool_]] = []
        truncation_values: list[Array] = []
        truncated: list[NDArray[np.bool_]] = []
        opponent_observations: list[Array] = []
        opponent_actions: list[NDArray[np.int64]] = []
        self.finished_returns = []
        revision = actor.model.revision
        acting: list[ActingOutput] = []
        for _ in range(self.steps):
            acted = actor.step(trace=True)
            acting.append(acted.acting)
            result = acted.arena.result
            if acted.encoder_input is not None:
                encoder_inputs.append(acted.encoder_input)
            observations.append(acted.observation)
            starts.append(acted.episode_start)
            actions.append(acted.action)
            rewards.append(result.reward)
            dones.append(acted.done)
            truncation_values.append(acted.truncation_value)
            truncated.append(acted.truncated)
            opponent_observations.append(acted.opponent_observation)
            opponent_actions.append(acted.arena.opponent_action)
            if result.done.any():
                self.finished_returns.extend(result.episode_return[result.done].tolist())
        bootstrap_input = actor.encoder_input()
        if bootstrap_input is not None:
            encoder_inputs.append(bootstrap_input)
        observations.append(actor.observation)
        starts.append(actor.episode_start)
        return Chunk(
            encoder_input=torch.from_numpy(stack_steps(encoder_inputs)) if encoder_inputs else None,
            observation=torch.from_numpy(stack_steps(observations)),
            episode_start=torch.from_numpy(stack_steps(starts)),
            action=torch.from_numpy(stack_steps(actions)),
            reward=torch.from_numpy(stack_steps(rewards)),
            done=torch.from_numpy(stack_steps(dones)),
            truncation_value=torch.from_numpy(stack_steps(truncation_values)),
            truncated=torch.from_numpy(stack_steps(truncated)),
            opponent_observation=torch.from_numpy(stack_steps(opponent_observations)),
            opponent_action=torch.from_numpy(stack_steps(opponent_actions)),
            initial_state=initial_state,
            acting=record_acting(acting, revision),
        )
