"""The acting step of an :class:`AgentModel` evaluated with NumPy.

Acting is one small batch at a time (10 environment copies, or one agent node's observation),
where torch spends far longer dispatching each of its ~40 operations than computing them. This
module evaluates the same step (LSTM cell, linear+ReLU, Gaussian head, actor-critic) as ~25 NumPy
operations on *views* of the torch parameters: an optimiser step on the model is seen at once,
nothing is copied. Results equal the torch forward to float32 rounding (tested). (Its products
ran about twice as fast in an ad hoc timing when the weight matrices are stored transposed, as the
trainer's optimiser lays them out: OpenBLAS multiplies a 10-row batch faster by a row-major
(in, out) matrix.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from torch import Tensor, nn

from liom_agent_node.agent_model import AgentModel

__all__ = ['ActingOutput', 'ActingTrace', 'EncoderStep', 'NumpyActing', 'one_hot_codes', 'reset_rows']

Array = NDArray[np.float32]


class ActingTrace(NamedTuple):
    """The intermediate values of one acting step, which a trainer's backward pass reuses.

    With the encoder-related fields ``None`` for a model without an opponent model.
    """

    previous_hidden: Array | None
    """LSTM hidden state the step started from (after any episode-start reset), (batch, lstm_size)."""
    previous_cell: Array | None
    """LSTM cell state the step started from."""
    gates: Array | None
    """LSTM gate activations sigmoid(i), sigmoid(f), tanh(g), sigmoid(o), (batch, 4 lstm_size)."""
    features: Array | None
    """The encoder's linear+ReLU layer, (batch, hidden_size)."""
    gaussian: Array | None
    """[mu, log sigma^2], (batch, 2 latent_dim)."""
    policy_layers: tuple[Array, Array, Array]
    """Input of each actor-critic layer: [o1, mu(z)] and the two hidden layers' outputs."""
    policy_output: Array
    """The actor-critic's last layer: logits then value, (batch, sum(action_sizes) + 1)."""


class EncoderStep(NamedTuple):
    """The encoder's values on one step for a batch."""

    gates: Array
    """LSTM gate activations sigmoid(i), sigmoid(f), tanh(g), sigmoid(o), (batch, 4 lstm_size)."""
    cell: Array
    """LSTM cell state after the step, (batch, lstm_size)."""
    hidden: Array
    """LSTM hidden state (output) after the step."""
    features: Array
    """The linear+ReLU layer, (batch, hidden_size)."""
    gaussian: Array
    """[mu, log sigma^2], (batch, 2 latent_dim)."""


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
    trace: ActingTrace | None = None
    """Intermediate values, when asked for."""


def _view(tensor: Tensor) -> Array:
    """The parameter's memory as an array, matrices as (in, out): later changes show through."""
    array: Array = tensor.detach().numpy()
    return array.T if array.ndim == 2 else array


class NumpyActing:
    """Evaluates :class:`AgentModel`'s acting step with NumPy, on views of its parameters."""

    def __init__(self, model: AgentModel) -> None:
        self.config = model.config
        self.lstm_size = model.config.lstm_size
        self.latent_dim = model.config.latent_dim
        self.input_scale = np.float32(model.config.encoder_input_scale)
        """The encoder reads its per-step input times this (:class:`OpponentEncoder`)."""
        self.encoder: dict[str, Array] | None = None
        if model.encoder is not None:
            weight_ih, weight_hh, bias_ih, bias_hh = model.encoder.lstm.all_weights[0]
            self.encoder = {
                'w_ih': _view(weight_ih),
                'w_hh': _view(weight_hh),
                'b_ih': _view(bias_ih),
                'b_hh': _view(bias_hh),
                'w_hidden': _view(model.encoder.hidden.weight),
                'b_hidden': _view(model.encoder.hidden.bias),
                'w_gaussian': _view(model.encoder.gaussian.weight),
                'b_gaussian': _view(model.encoder.gaussian.bias),
            }
        layers = [layer for layer in model.policy.modules() if isinstance(layer, nn.Linear)]
        self.policy = [(_view(layer.weight), _view(layer.bias)) for layer in layers]
        # Gate order i, f, g, o (torch's): 1/2 for the sigmoid gates, 1 for the tanh candidate.
        self._gate_scale = np.repeat(np.array([0.5, 0.5, 1.0, 0.5], np.float32), self.lstm_size)
        self._gate_offset = np.repeat(np.array([0.5, 0.5, 0.0, 0.5], np.float32), self.lstm_size)

    def initial_state(self, batch: int) -> tuple[Array, Array] | None:
        """Zero LSTM state for ``batch`` rows, or ``None`` without an encoder."""
        if self.encoder is None:
            return None
        return np.zeros((batch, self.lstm_size), np.float32), np.zeros((batch, self.lstm_size), np.float32)

    def step(
        self,
        encoder_input: Array | None,
        observation: Array,
        state: tuple[Array, Array] | None,
        trace: bool = False,
    ) -> ActingOutput:
        """Encoder step (if any), then the actor-critic on [o1, mu(z)]; with ``trace``, its intermediates.

        ``state`` is only read; with ``trace`` the caller must not modify it in place afterwards.
        """
        encoded: EncoderStep | None = None
        policy_input = observation
        if self.encoder is not None:
            if encoder_input is None or state is None:
                msg = 'a model with an opponent encoder needs its per-step input and state'
                raise ValueError(msg)
            encoded = self.encoder_step(encoder_input, state)
            policy_input = np.concatenate([observation, encoded.gaussian[:, : self.latent_dim]], axis=1)
        (w1, b1), (w2, b2), (w3, b3) = self.policy
        first: Array = policy_input @ w1
        first += b1
        np.maximum(first, np.float32(0.0), out=first)
        second: Array = first @ w2
        second += b2
        np.maximum(second, np.float32(0.0), out=second)
        out: Array = second @ w3
        out += b3
        recorded = None
        if trace:
            previous = (None, None) if state is None else state
            recorded = ActingTrace(
                previous[0],
                previous[1],
                None if encoded is None else encoded.gates,
                None if encoded is None else encoded.features,
                None if encoded is None else encoded.gaussian,
                (policy_input, first, second),
                out,
            )
        if encoded is None:
            return ActingOutput(out[:, :-1], out[:, -1], None, None, None, None, recorded)
        latent = self.latent_dim
        return ActingOutput(
            out[:, :-1],
            out[:, -1],
            encoded.gaussian[:, :latent],
            encoded.gaussian[:, latent:],
            encoded.hidden,
            encoded.cell,
            recorded,
        )

    def encoder_step(self, encoder_input: Array, state: tuple[Array, Array]) -> EncoderStep:
        """The encoder alone on one step: LSTM cell, linear+ReLU, Gaussian head (needs an encoder).

        ``state`` is only read.
        """
        e = self.encoder_weights()
        gates = self.scaled(encoder_input) @ e['w_ih']
        gates += state[0] @ e['w_hh']
        gates += e['b_ih']
        gates += e['b_hh']
        cell, hidden = self.lstm_cell(gates, state[1])
        features, gaussian = self.encoder_heads(hidden)
        return EncoderStep(gates, cell, hidden, features, gaussian)

    def scaled(self, encoder_input: Array) -> Array:
        """What the LSTM reads of per-step inputs: the inputs times :attr:`input_scale`."""
        return encoder_input if self.input_scale == 1.0 else encoder_input * self.input_scale

    def lstm_cell(self, gates: Array, previous_cell: Array) -> tuple[Array, Array]:
        """The LSTM cell from its gates' pre-activations: (cell, hidden); ``gates`` activated in place."""
        size = self.lstm_size
        # sigmoid(x) = 1/2 + 1/2 tanh(x / 2) for i, f, o and tanh for g, in place on all gates
        # at once; the tanh form cannot overflow.
        gates *= self._gate_scale
        np.tanh(gates, out=gates)
        gates *= self._gate_scale
        gates += self._gate_offset
        candidate = gates[..., 2 * size : 3 * size]
        cell = gates[..., size : 2 * size] * previous_cell + gates[..., :size] * candidate
        hidden = gates[..., 3 * size :] * np.tanh(cell)
        return cell, hidden

    def encoder_heads(self, hidden: Array) -> tuple[Array, Array]:
        """The encoder's linear+ReLU layer and Gaussian head on LSTM outputs.

        Returns (features, [mu, log sigma^2]).
        """
        e = self.encoder_weights()
        features: Array = hidden @ e['w_hidden']
        features += e['b_hidden']
        np.maximum(features, np.float32(0.0), out=features)
        gaussian: Array = features @ e['w_gaussian']
        gaussian += e['b_gaussian']
        return features, gaussian

    def encoder_weights(self) -> dict[str, Array]:
        """The encoder's parameter views by name, matrices as (in, out) (needs an encoder)."""
        if self.encoder is None:
            msg = 'the model has no opponent encoder'
            raise ValueError(msg)
        return self.encoder


def reset_rows(state: tuple[Array, Array], keep: NDArray[np.bool_]) -> tuple[Array, Array]:
    """Zero the LSTM state of rows where ``keep`` (batch, 1) is False: they start an episode.

    Returns new arrays; the given ones (maybe a traced step's output) are left as they are.
    """
    return state[0] * keep, state[1] * keep


def one_hot_codes(action: NDArray[np.int64], sizes: tuple[int, ...]) -> Array:
    """Concatenated one-hot codes of actions (batch, components) -> (batch, sum(sizes)) float32."""
    code = np.zeros((action.shape[0], sum(sizes)), np.float32)
    offset = 0
    for k, size in enumerate(sizes):
        code[np.arange(action.shape[0]), offset + action[:, k]] = 1.0
        offset += size
    return code
