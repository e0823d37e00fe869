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

__all__ = ['AgentAnswer', 'LocalAgent', 'check_update', 'model_update']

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


def model_update(model: AgentModel, version: int) -> ModelWeights:
    """The model as a model update of ``version`` (what a trainer publishes)."""
    return ModelWeights(
        version=version,
        environment=model.config.environment,
        method=model.config.method,
        config=model.config.to_json(),
        tensors=model_weights(model),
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
