"""The acting step of an :class:`AgentModel` evaluated with NumPy on the model's own weights.

Acting is one small batch at a time (10 environment copies, or one agent node's observation),
where torch spends far longer dispatching each of its ~40 operations than computing them. This
module evaluates the same step (LSTM cell, linear+ReLU, Gaussian head, actor-critic) as ~25 NumPy
operations on *views* of the torch parameters: an optimiser step on the model is seen at once,
nothing is copied. Results equal the torch forward to float32 rounding (tested).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel

__all__ = ['ActingOutput', 'NumpyActing', 'one_hot_codes', 'sample_actions']

Array = NDArray[np.float32]


class ActingOutput(NamedTuple):
    """One acting step for a batch."""

    logits: Array
    """Concatenated action logits, (batch, sum(action_sizes))."""
    value: Array
    """V(o1, mu(z)), (batch,)."""
    mean: Array | None
    """mu(z_t), (batch, latent_dim); ``None`` without an opponent model."""
    log_variance: Array | None
    """log sigma^2(z_t), (batch, latent_dim)."""
    hidden: Array | None
    """Encoder LSTM hidden state after the step, (batch, lstm_size)."""
    cell: Array | None
    """Encoder LSTM cell state after the step."""


def _view(tensor: object) -> Array:
    # detach().numpy() shares the parameter's storage: later optimiser steps show through.
    return tensor.detach().numpy()  # type: ignore[attr-defined, no-any-return]


def _sigmoid(x: Array) -> Array:
    # tanh form: no overflow for large negative inputs, unlike 1 / (1 + exp(-x)).
    squashed: Array = np.float32(0.5) * (np.float32(1.0) + np.tanh(np.float32(0.5) * x))
    return squashed


class NumpyActing:
    """Evaluates :class:`AgentModel`'s acting step with NumPy, on views of its parameters."""

    def __init__(self, model: AgentModel) -> None:
        self.config = model.config
        self.encoder: dict[str, Array] | None = None
        if model.encoder is not None:
            lstm = model.encoder.lstm
            self.encoder = {
                'w_ih': _view(lstm.weight_ih_l0).T,
                'w_hh': _view(lstm.weight_hh_l0).T,
                'b_ih': _view(lstm.bias_ih_l0),
                'b_hh': _view(lstm.bias_hh_l0),
                'w_hidden': _view(model.encoder.hidden.weight).T,
                'b_hidden': _view(model.encoder.hidden.bias),
                'w_gaussian': _view(model.encoder.gaussian.weight).T,
                'b_gaussian': _view(model.encoder.gaussian.bias),
            }
        trunk = model.policy.trunk
        self.policy = [
            (_view(trunk[0].weight).T, _view(trunk[0].bias)),
            (_view(trunk[2].weight).T, _view(trunk[2].bias)),
            (_view(model.policy.head.weight).T, _view(model.policy.head.bias)),
        ]
        self.lstm_size = model.config.lstm_size
        self.latent_dim = model.config.latent_dim

    def initial_state(self, batch: int) -> tuple[Array, Array] | None:
        """Zero LSTM state for ``batch`` rows, or ``None`` without an encoder."""
        if self.encoder is None:
            return None
        return np.zeros((batch, self.lstm_size), np.float32), np.zeros((batch, self.lstm_size), np.float32)

    def step(
        self, encoder_input: Array | None, observation: Array, state: tuple[Array, Array] | None
    ) -> ActingOutput:
        """Encoder step (if any), then the actor-critic on [o1, mu(z)]."""
        mean = log_variance = hidden = cell = None
        policy_input = observation
        if self.encoder is not None:
            if encoder_input is None or state is None:
                msg = 'a model with an opponent encoder needs its per-step input and state'
                raise ValueError(msg)
            e = self.encoder
            size = self.lstm_size
            gates = encoder_input @ e['w_ih'] + e['b_ih'] + state[0] @ e['w_hh'] + e['b_hh']
            squashed = _sigmoid(gates)
            candidate = np.tanh(gates[:, 2 * size : 3 * size])
            cell = squashed[:, size : 2 * size] * state[1] + squashed[:, :size] * candidate
            hidden = squashed[:, 3 * size :] * np.tanh(cell)
            features = np.maximum(hidden @ e['w_hidden'] + e['b_hidden'], np.float32(0.0))
            gaussian = features @ e['w_gaussian'] + e['b_gaussian']
            mean, log_variance = gaussian[:, : self.latent_dim], gaussian[:, self.latent_dim :]
            policy_input = np.concatenate([observation, mean], axis=1)
        (w1, b1), (w2, b2), (w3, b3) = self.policy
        x = np.maximum(policy_input @ w1 + b1, np.float32(0.0))
        x = np.maximum(x @ w2 + b2, np.float32(0.0))
        out = x @ w3 + b3
        return ActingOutput(out[:, :-1], out[:, -1], mean, log_variance, hidden, cell)


def one_hot_codes(action: NDArray[np.int64], sizes: tuple[int, ...]) -> Array:
    """Concatenated one-hot codes of actions (batch, components) -> (batch, sum(sizes)) float32."""
    code = np.zeros((action.shape[0], sum(sizes)), np.float32)
    offset = 0
    for k, size in enumerate(sizes):
        code[np.arange(action.shape[0]), offset + action[:, k]] = 1.0
        offset += size
    return code


def sample_actions(logits: Array, noise: Array, sizes: tuple[int, ...]) -> NDArray[np.int64]:
    """Gumbel-max draws from softmax(logits) per component, given standard Gumbel ``noise``."""
    scores = logits + noise
    out: NDArray[np.int64]
    if len(sizes) == 1:
        out = scores.argmax(axis=1)[:, None]
        return out
    out = np.empty((logits.shape[0], len(sizes)), np.int64)
    offset = 0
    for k, size in enumerate(sizes):
        out[:, k] = scores[:, offset : offset + size].argmax(axis=1)
        offset += size
    return out
