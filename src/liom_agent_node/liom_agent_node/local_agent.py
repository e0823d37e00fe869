"""The controlled agent at execution time, without ROS: encoder and policy on local information only.

:class:`LocalAgent` answers observation rows of any copies of one arena. Per copy it keeps what
the encoder needs from the agent's own past: the LSTM state, the previous action (one-hot) and the
episode it belongs to. A row at step 0, or of an episode other than the one remembered, starts
afresh (zero state, no previous action or reward), so a copy that skipped steps (a timeout) or an
agent that joins mid-run never carries memory across episodes. The reward of a row is r_{t-1},
as the observation message carries it. Nothing here can read the opponent.

:func:`check_update` decides whether a model update may replace the current model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel, AgentModelConfig, load_weights, model_weights
from liom_agent_node.inference import NumpyActing, one_hot_codes
from liom_msgs_py.actions import sample_actions
from liom_msgs_py.batches import ModelWeights

__all__ = ['AgentAnswer', 'LocalAgent', 'TrainingPace', 'check_update', 'model_update']

Array = NDArray[np.float32]


@dataclass(frozen=True)
class AgentAnswer:
    """Actions and embedding for the answered rows."""

    action: NDArray[np.int64]
    """(rows, components)."""
    mean: Array | None
    """mu(z_t), (rows, latent_dim); ``None`` without an opponent model."""
    log_variance: Array | None


class LocalAgent:
    """Acts for the copies of one arena with an execution model (LIOM or NOM).

    Args:
        model: The execution model (its encoder, if any, reads local information only).
        seed: Seed of the action sampling.
    """

    def __init__(self, model: AgentModel, seed: int = 0) -> None:
        if model.config.has_encoder and model.config.local_inputs is None:
            msg = f'method {model.config.method!r} reads the opponent: not an execution model'
            raise ValueError(msg)
        self.model = model
        self.acting = NumpyActing(model)
        self.rng = np.random.default_rng(seed)
        sizes = model.config.action_sizes
        self._action_sizes = sizes
        self._episode = np.full(0, -1, dtype=np.int64)
        self._next_step = np.zeros(0, dtype=np.int64)
        self._previous_action = np.zeros((0, sum(sizes)), np.float32)
        lstm = model.config.lstm_size if model.config.has_encoder else 0
        self._hidden = np.zeros((0, lstm), np.float32)
        self._cell = np.zeros((0, lstm), np.float32)

    def _grow(self, copies: int) -> None:
        have = self._episode.shape[0]
        if copies <= have:
            return
        extra = copies - have
        self._episode = np.concatenate([self._episode, np.full(extra, -1, np.int64)])
        self._next_step = np.concatenate([self._next_step, np.zeros(extra, np.int64)])
        self._previous_action = np.concatenate(
            [self._previous_action, np.zeros((extra, self._previous_action.shape[1]), np.float32)]
        )
        self._hidden = np.concatenate([self._hidden, np.zeros((extra, self._hidden.shape[1]), np.float32)])
        self._cell = np.concatenate([self._cell, np.zeros((extra, self._cell.shape[1]), np.float32)])

    def act(
        self,
        copy: NDArray[np.int64],
        episode: NDArray[np.int64],
        step: NDArray[np.int64],
        observation: Array,
        reward: Array,
    ) -> AgentAnswer:
        """Encode and act for each row (distinct copies), sampling from the stochastic policy."""
        self._grow(int(copy.max()) + 1 if copy.size else 0)
        fresh = (step == 0) | (episode != self._episode[copy]) | (step != self._next_step[copy])
        previous_action = np.where(fresh[:, None], np.float32(0.0), self._previous_action[copy])
        previous_reward = np.where(fresh, np.float32(0.0), reward).astype(np.float32)
        config = self.model.config
        encoder_input = None
        state = None
        if config.has_encoder and config.local_inputs is not None:
            keep = ~fresh[:, None]
            state = (self._hidden[copy] * keep, self._cell[copy] * keep)
            encoder_input = config.local_inputs.build(observation, previous_action, previous_reward)
        out = self.acting.step(encoder_input, observation, state)
        noise = self.rng.gumbel(size=out.logits.shape).astype(np.float32)
        action = sample_actions(out.logits, noise, self._action_sizes)
        if out.hidden is not None and out.cell is not None:
            self._hidden[copy] = out.hidden
            self._cell[copy] = out.cell
        self._previous_action[copy] = one_hot_codes(action, self._action_sizes)
        self._episode[copy] = episode
        self._next_step[copy] = step + 1
        return AgentAnswer(action, out.mean, out.log_variance)

    def forget(self) -> None:
        """Drop every copy's memory (the next row of each copy starts afresh)."""
        self._episode[:] = -1


class TrainingPace:
    """How far an arena's agent may run ahead of what the trainer has learned from, in ticks.

    A2C learns from the policy it updates. An agent that answered ``ticks_ahead`` ticks the
    trainer has not yet learned from holds the next tick until a model update says the trainer
    learned from them (:attr:`ModelWeights.trained_arenas`, each entry ``rollout_length`` ticks of
    that arena). With ``ticks_ahead`` = T (the rollout length) the arena acts T steps and waits
    for the update learned from exactly those: policy lag 0, as in-process. With 2T it acts the
    next T steps while the trainer learns from the last: lag 1, and collection overlaps learning.
    A paced agent also waits for the trainer's first model before its first answer, so that no
    tick is answered by the checkpoint it loaded. 0 turns pacing off (execution).

    Args:
        ticks_ahead: Most ticks answered beyond those learned from (0: no limit).
        arena: This agent's arena namespace, as the trainer names it in its updates.
    """

    def __init__(self, ticks_ahead: int, arena: str) -> None:
        if ticks_ahead < 0:
            msg = f'ticks_ahead must be >= 0, got {ticks_ahead}'
            raise ValueError(msg)
        self.ticks_ahead = ticks_ahead
        self.arena = arena
        self.ahead = 0
        """Ticks answered that no update has reported learned from yet."""
        self.started = ticks_ahead == 0
        """Whether a trainer's model has arrived (or waiting for one was given up)."""
        self._learned_total: int | None = None
        """The trainer's count of chunks learned from this arena, as of the last update heard."""

    def may_answer(self) -> bool:
        """Whether the next tick may be answered now."""
        return self.ticks_ahead == 0 or (self.started and self.ahead < self.ticks_ahead)

    def answered(self) -> None:
        """One more tick answered."""
        self.ahead += 1

    def learned(self, update: ModelWeights) -> bool:
        """Account for what ``update`` learned from this arena; return whether it learned from any.

        The chunks learned are the rise of the trainer's running count for this arena since the
        last update heard (:attr:`ModelWeights.learned_chunks`), so an update that never arrived
        (the model topic keeps only the latest) is made up for by the next one; at the first
        update heard, or when the count falls (another trainer), and from a trainer without
        counts, they are the update's own ``trained_arenas``. Never below zero: a trainer may
        learn from ticks a previous agent of this arena answered.
        """
        chunks = update.trained_arenas.count(self.arena)
        if update.learned_chunks:
            total = update.learned_chunks.get(self.arena, 0)
            if self._learned_total is not None and total >= self._learned_total:
                chunks = total - self._learned_total
            self._learned_total = total
        self.ahead = max(0, self.ahead - chunks * update.rollout_length)
        first, self.started = not self.started, True
        return chunks > 0 or first

    def forgive(self) -> None:
        """Start counting afresh (a hold ran out: the trainer may be waiting for the held tick)."""
        self.ahead = 0
        self.started = True

    def new_trainer(self) -> None:
        """Start counting afresh for a new trainer: its running counts start again from zero."""
        self.forgive()
        self._learned_total = None


def model_update(
    model: AgentModel,
    version: int,
    trained_arenas: tuple[str, ...] = (),
    rollout_length: int = 0,
    learned_chunks: dict[str, int] | None = None,
) -> ModelWeights:
    """The model as a model update of ``version`` (what a trainer publishes).

    ``trained_arenas`` names the arena of every chunk of ``rollout_length`` steps per copy learned
    from since the previous update; ``learned_chunks`` counts each arena's chunks learned from
    since the trainer started.
    """
    return ModelWeights(
        version=version,
        environment=model.config.environment,
        method=model.config.method,
        config=model.config.to_json(),
        tensors=model_weights(model),
        trained_arenas=trained_arenas,
        rollout_length=rollout_length,
        learned_chunks=dict(learned_chunks or {}),
    )


def check_update(model: AgentModel, current_version: int, update: ModelWeights) -> str | None:
    """Why ``update`` may not replace ``model`` (at ``current_version``), or ``None`` if it may.

    The message's checksum has been verified by the codec already; here the update must be newer
    and be a model of exactly this kind: environment, method, configuration, tensor names and shapes.
    """
    if update.version <= current_version:
        return f'version {update.version} is not newer than the current {current_version}'
    config = model.config
    if (update.environment, update.method) != (config.environment, config.method):
        return (
            f'it is a {update.method!r} model of {update.environment!r}, this agent runs '
            f'{config.method!r} on {config.environment!r}'
        )
    try:
        other = AgentModelConfig.from_json(update.config)
    except ValueError as error:
        return str(error)
    if other != config:
        return f"its configuration {other} differs from this model's {config}"
    expected = {name: tuple(value.shape) for name, value in model.state_dict().items()}
    if update.shapes() != expected:
        return f"tensor shapes {update.shapes()} differ from the model's {expected}"
    return None


def apply_update(model: AgentModel, update: ModelWeights) -> None:
    """Load a checked update into ``model`` in place."""
    load_weights(model, update.tensors, f'model update {update.version}')
