"""The gradient of the update's loss, (8) + (9), derived by hand and evaluated with NumPy.

:meth:`liom_trainer.learner.Learner.loss` states the loss with torch modules and autograd; that is
the definition. Training runs this module instead: on a 5 x 10 chunk the autograd version is of
the order of a thousand tiny torch operations (an ad hoc profile) whose dispatch costs several
times their arithmetic, while the same forward and backward pass written out here is a few
hundred NumPy operations on the same weights (views, nothing copied), with the gradients written
straight into the optimiser's flat gradient buffers. A test holds the two equal to float
rounding for every method and environment.

Notation follows the paper: o1 / a1 / r1 the controlled agent's, o-1 / a-1 the opponent's, mu and
log sigma^2 the encoder's Gaussian, z = mu + sigma * eps. Rows are the T * E steps of the chunk;
the bootstrap step T enters the forward pass only (its value, and through it the advantages).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from torch import Tensor, nn

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.inference import ActingOutput, NumpyActing, reset_rows
from liom_trainer.config import TrainConfig
from liom_trainer.decoder import OpponentDecoder
from liom_trainer.time_major import stack_steps

__all__ = [
    'ActingRecord',
    'AdvantageFn',
    'ChunkArrays',
    'EncoderPass',
    'HandGradients',
    'Noise',
    'StepArrays',
    'hand_gradient_gap',
    'record_acting',
]

Array = NDArray[np.float32]

AdvantageFn = Callable[[Array, Array], tuple[Array, Array]]
"""(V of steps 0..T-1 (T, E), V of step T (E,)) -> (advantage, returns), each (T, E)."""


class ChunkArrays(NamedTuple):
    """A :class:`~liom_trainer.learner.Chunk` as NumPy arrays (same shapes, shared memory)."""

    encoder_input: Array | None
    observation: Array
    episode_start: NDArray[np.bool_]
    action: NDArray[np.int64]
    opponent_observation: Array
    opponent_action: NDArray[np.int64]
    initial_state: tuple[Array, Array] | None


class StepArrays(NamedTuple):
    """:class:`~liom_trainer.learner.ReplayedSteps` as NumPy arrays, (N, ...) each."""

    encoder_input: Array
    hidden: Array
    cell: Array
    opponent_observation: Array
    opponent_action: NDArray[np.int64]


class Noise(NamedTuple):
    """The random draws of one VAE loss evaluation, (T * E, latent_dim) each."""

    epsilon: Array
    """eps of the reparameterisation z = mu + sigma * eps."""
    prior: Array
    """Samples of the prior N(0, I) for the MMD."""


def hand_gradient_gap(config: TrainConfig) -> str | None:
    """What in ``config`` this module's gradient does not compute (``None``: it covers it all)."""
    if config.sigma_max > 0:
        return 'sigma_max bounds log sigma^2 with a clamp'
    return None


def _grad(parameter: Tensor) -> Array:
    if parameter.grad is None:
        msg = 'hand gradients need every parameter to hold its gradient buffer (FlatAdam sets it)'
        raise ValueError(msg)
    view: Array = parameter.grad.numpy()
    return view


class _Dense:
    """y = x W^T + b on views of a torch Linear's weight, bias and their gradients."""

    def __init__(self, layer: nn.Linear) -> None:
        self.weight: Array = layer.weight.detach().numpy()
        self.bias: Array = layer.bias.detach().numpy()
        self.weight_grad = _grad(layer.weight)
        self.bias_grad = _grad(layer.bias)

    def forward(self, x: Array) -> Array:
        y: Array = x @ self.weight.T
        y += self.bias
        return y

    def backward(self, dy: Array, x: Array, input_grad: bool = True) -> Array | None:
        """Write dL/dW and dL/db (each parameter is used once per loss); return dL/dx if asked."""
        # Written as its transpose: the trainer stores weight matrices (in, out) row-major.
        np.matmul(x.T, dy, out=self.weight_grad.T)
        np.sum(dy, axis=0, out=self.bias_grad)
        if not input_grad:
            return None
        dx: Array = dy @ self.weight
        return dx


class _ReluMlp:
    """Linear layers with ReLU between them (the paper's feed-forward nets), with their backward."""

    def __init__(self, layers: list[nn.Linear]) -> None:
        self.layers = [_Dense(layer) for layer in layers]

    def forward(self, x: Array) -> list[Array]:
        """Every layer's input, then the output: [x, h1, ..., y]."""
        activations = [x]
        for k, layer in enumerate(self.layers):
            y = layer.forward(activations[-1])
            if k < len(self.layers) - 1:
                np.maximum(y, np.float32(0.0), out=y)
            activations.append(y)
        return activations

    def backward(self, dy: Array, activations: list[Array], input_grad: bool) -> Array | None:
        """Backward from dL/dy through every layer; dL/dx if ``input_grad``."""
        for k in range(len(self.layers) - 1, -1, -1):
            dx = self.layers[k].backward(dy, activations[k], input_grad=k > 0 or input_grad)
            if k == 0:
                return dx
            assert dx is not None
            dy = dx * (activations[k] > 0)
        return None


def _mlp_layers(module: nn.Module) -> list[nn.Linear]:
    return [layer for layer in module.modules() if isinstance(layer, nn.Linear)]


class _Categoricals(NamedTuple):
    log_probs: list[Array]
    probs: list[Array]


def _categoricals(logits: Array, sizes: tuple[int, ...]) -> _Categoricals:
    log_probs, probs = [], []
    offset = 0
    for size in sizes:
        part = logits[:, offset : offset + size]
        shifted = part - part.max(axis=1, keepdims=True)
        log_p = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))
        log_probs.append(log_p)
        probs.append(np.exp(log_p))
        offset += size
    return _Categoricals(log_probs, probs)


def _chosen(log_probs: list[Array], action: NDArray[np.int64]) -> Array:
    """Sum over components of log pi(a), (rows,)."""
    rows = np.arange(action.shape[0])
    total: Array = log_probs[0][rows, action[:, 0]]
    for k in range(1, len(log_probs)):
        total = total + log_probs[k][rows, action[:, k]]
    return total


def _minus_one_hot_plus_probs(probs: list[Array], action: NDArray[np.int64]) -> Array:
    """d(-log pi(a))/d logits, (rows, sum(sizes)): p - onehot(a) per component."""
    grad = np.concatenate(probs, axis=1) if len(probs) > 1 else probs[0].copy()
    rows = np.arange(action.shape[0])
    offset = 0
    for k, p in enumerate(probs):
        grad[rows, offset + action[:, k]] -= np.float32(1.0)
        offset += p.shape[1]
    return grad


class HandGradients:
    """Forward and backward pass of (8) + (9) for one model, decoder and configuration."""

    def __init__(self, model: AgentModel, decoder: OpponentDecoder | None, config: TrainConfig) -> None:
        self.config = config
        self.model = model
        self.acting = NumpyActing(model)
        self.action_sizes = model.config.action_sizes
        self.policy = _ReluMlp([*_mlp_layers(model.policy.trunk), model.policy.head])
        self.encoder = model.encoder
        if model.encoder is not None and decoder is not None:
            self.lstm_size = model.encoder.lstm_size
            self.latent_dim = model.encoder.latent_dim
            w_ih, w_hh, b_ih, b_hh = model.encoder.lstm.all_weights[0]
            self.w_hh: Array = w_hh.detach().numpy()
            self.w_ih_grad = _grad(w_ih)
            self.w_hh_grad = _grad(w_hh)
            self.b_ih_grad = _grad(b_ih)
            self.b_hh_grad = _grad(b_hh)
            self.hidden = _Dense(model.encoder.hidden)
            self.gaussian = _Dense(model.encoder.gaussian)
            self.observation_net = _ReluMlp(_mlp_layers(decoder.observation_net))
            self.action_net = _ReluMlp(_mlp_layers(decoder.action_net))
            self.opponent_action_sizes = decoder.opponent_action_sizes
            self.decoder_reads_observation = decoder.reads_observation

    def compute(
        self,
        chunk: ChunkArrays,
        record: ActingRecord | None,
        noise: Noise | None,
        advantages: AdvantageFn,
        vae_chunk: ChunkArrays | None = None,
        replayed: StepArrays | None = None,
    ) -> NDArray[np.float64]:
        """Write the loss's gradient into every parameter's gradient buffer; return the metrics.

        Args:
            chunk: The experience.
            record: The forward pass of steps 0..T-1 as acting computed it, if it was recorded
                with the current weights; ``None`` recomputes it.
            noise: The VAE loss's random draws (``None`` without an opponent model).
            advantages: Maps (values of steps 0..T-1, value of step T) to (advantage, returns),
                the A2C targets; shared with the autograd loss.
            vae_chunk: The chunk the VAE loss is computed on, if not ``chunk``: ``chunk``'s copies
                first, then earlier ones, whose encoder pass is recomputed (``noise`` is drawn
                for all its rows).
            replayed: Single steps of earlier chunks whose VAE loss is computed after
                ``vae_chunk``'s rows, each one encoder step from its stored state.

        Returns:
            :data:`~liom_trainer.learner.METRICS` as float64.
        """
        steps, copies = chunk.action.shape[:2]
        rows = steps * copies
        config = self.config
        metrics = np.zeros(7)
        if self.encoder is not None and (chunk.encoder_input is None or chunk.initial_state is None):
            msg = 'the chunk has no encoder input or initial state for the opponent model'
            raise ValueError(msg)
        if record is None:
            record = self.replay(chunk)

        # A2C, eq. (8): -A log pi(a) + c/2 (R - V)^2 - beta H, averaged over the rows.
        out = record.policy_output.reshape(rows, -1)
        value = out[:, -1].reshape(steps, copies)
        advantage, returns = advantages(value, self._bootstrap_value(chunk, record))
        dist = _categoricals(out[:, :-1], self.action_sizes)
        action = chunk.action.reshape(rows, -1)
        advantage_rows = advantage.reshape(rows).astype(np.float32)
        # H of each action component, (rows, 1) each; the entropy is their sum.
        entropies = [
            -(p * log_p).sum(axis=1, keepdims=True)
            for p, log_p in zip(dist.probs, dist.log_probs, strict=True)
        ]
        value_error = out[:, -1] - returns.reshape(rows).astype(np.float32)
        metrics[0] = -float((advantage_rows * _chosen(dist.log_probs, action)).mean())
        metrics[1] = 0.5 * float((value_error * value_error).mean())
        metrics[2] = float(sum(entropies).mean())
        d_out = np.empty_like(out)
        d_logits = _minus_one_hot_plus_probs(dist.probs, action) * advantage_rows[:, None]
        # dH/dlogit_j = -p_j (log p_j + H), per component.
        offset = 0
        for p, log_p, entropy in zip(dist.probs, dist.log_probs, entropies, strict=True):
            size = p.shape[1]
            d_logits[:, offset : offset + size] += config.entropy_coef * p * (log_p + entropy)
            offset += size
        d_out[:, :-1] = d_logits
        if config.value_huber_delta > 0:  # the Huber loss's gradient: the error, clipped to delta
            d_out[:, -1] = config.value_coef * np.clip(
                value_error, -config.value_huber_delta, config.value_huber_delta
            )
        else:
            d_out[:, -1] = config.value_coef * value_error
        d_out /= np.float32(rows)
        layers = [layer.reshape(rows, -1) for layer in record.policy_layers]
        self.policy.backward(d_out, layers, input_grad=False)

        if self.encoder is not None and noise is not None:
            encoded = _encoder_pass(record)
            if vae_chunk is None:
                vae_chunk = chunk
            else:
                # The batch's first copies are this chunk's, whose encoder pass is at hand: only
                # the earlier chunks' encoder runs again, with the current weights.
                encoded = _join_copies(encoded, self.replay_encoder(_copies_from(vae_chunk, copies)))
            metrics[3:] = self._vae(vae_chunk, encoded, noise, copies, replayed)
        return metrics

    def replay(self, chunk: ChunkArrays) -> ActingRecord:
        """Recompute the acting steps 0..T-1 of a chunk from its initial state."""
        steps = chunk.action.shape[0]
        state = chunk.initial_state
        keep = ~chunk.episode_start[..., None]
        outputs = []
        for t in range(steps):
            if state is not None:
                # The state is zeroed before each episode's first step: no history crosses an episode.
                state = reset_rows(state, keep[t])
            step_input = None if chunk.encoder_input is None else chunk.encoder_input[t]
            out = self.acting.step(step_input, chunk.observation[t], state, trace=True)
            outputs.append(out)
            if out.hidden is not None and out.cell is not None:
                state = (out.hidden, out.cell)
        return record_acting(outputs, self.model.revision)

    def step_encoder(self, steps: StepArrays) -> EncoderPass:
        """One encoder step of each replayed row from its stored state, as a pass of length 1."""
        step = self.acting.encoder_step(steps.encoder_input, (steps.hidden, steps.cell))
        return EncoderPass(steps.hidden[None], steps.cell[None], *(part[None] for part in step))

    def replay_encoder(self, chunk: ChunkArrays) -> EncoderPass:
        """Recompute the encoder alone over a chunk's steps 0..T-1 from its initial state.

        Only the recurrence goes step by step: the input products and the heads take all
        steps in one product each.
        """
        if chunk.encoder_input is None or chunk.initial_state is None:
            msg = 'the chunk has no encoder input or initial state for the opponent model'
            raise ValueError(msg)
        acting = self.acting
        weights = acting.encoder_weights()
        steps = chunk.action.shape[0]
        keep = ~chunk.episode_start[:steps, :, None]
        gates = acting.scaled(chunk.encoder_input[:steps]) @ weights['w_ih']
        gates += weights['b_ih'] + weights['b_hh']
        previous_hidden = np.empty((steps, *chunk.initial_state[0].shape), np.float32)
        previous_cell = np.empty_like(previous_hidden)
        cell = np.empty_like(previous_hidden)
        hidden = np.empty_like(previous_hidden)
        state_hidden, state_cell = chunk.initial_state
        for t in range(steps):
            # The state is zeroed before each episode's first step: no history crosses an episode.
            np.multiply(state_hidden, keep[t], out=previous_hidden[t])
            np.multiply(state_cell, keep[t], out=previous_cell[t])
            gates[t] += previous_hidden[t] @ weights['w_hh']
            cell[t], hidden[t] = acting.lstm_cell(gates[t], previous_cell[t])
            state_hidden, state_cell = hidden[t], cell[t]
        features, gaussian = acting.encoder_heads(hidden)
        return EncoderPass(previous_hidden, previous_cell, gates, cell, hidden, features, gaussian)

    def _bootstrap_value(self, chunk: ChunkArrays, record: ActingRecord) -> Array:
        """V(s_T) of the step after the chunk, with the current weights, (E,)."""
        steps = chunk.action.shape[0]
        state = None
        if record.hidden is not None and record.cell is not None:
            keep = ~chunk.episode_start[steps, :, None]
            state = reset_rows((record.hidden[-1], record.cell[-1]), keep)
        step_input = None if chunk.encoder_input is None else chunk.encoder_input[steps]
        value: Array = self.acting.step(step_input, chunk.observation[steps], state).value
        return value

    def _vae(
        self,
        chunk: ChunkArrays,
        record: EncoderPass,
        noise: Noise,
        current_copies: int,
        replayed: StepArrays | None,
    ) -> Array:
        """VAE loss, eq. (9), and its gradient back through decoder and encoder.

        The first ``current_copies`` copies of ``chunk`` are the update's own; the others are
        earlier chunks, which reach the encoder only with ``vae_replay_trains_encoder``. The
        ``replayed`` steps' rows follow the chunk's.
        """
        latent = self.latent_dim
        chunk_rows = chunk.action.shape[0] * chunk.action.shape[1]
        gaussian = record.gaussian.reshape(chunk_rows, -1)
        features = record.features.reshape(chunk_rows, -1)
        hidden = record.hidden.reshape(chunk_rows, -1)
        opponent_observation = chunk.opponent_observation.reshape(chunk_rows, -1)
        opponent_action = chunk.opponent_action.reshape(chunk_rows, -1)
        step_pass = None
        if replayed is not None:
            step_pass = self.step_encoder(replayed)
            gaussian = np.concatenate([gaussian, step_pass.gaussian[0]])
            features = np.concatenate([features, step_pass.features[0]])
            hidden = np.concatenate([hidden, step_pass.hidden[0]])
            opponent_observation = np.concatenate([opponent_observation, replayed.opponent_observation])
            opponent_action = np.concatenate([opponent_action, replayed.opponent_action])
        rows = gaussian.shape[0]
        mean = gaussian[:, :latent]
        log_variance = gaussian[:, latent:]
        sigma = np.exp(np.float32(0.5) * log_variance)
        z = mean + sigma * noise.epsilon
        inv_rows = np.float32(1.0 / rows)

        # Observation term: 1/2 ||o_hat - o-1||^2 summed over dimensions, averaged over rows.
        observation_pass = self.observation_net.forward(z)
        error = observation_pass[-1] - opponent_observation
        observation_term = 0.5 * float((error * error).sum()) * inv_rows
        dz = self.observation_net.backward(error * inv_rows, observation_pass, input_grad=True)
        assert dz is not None

        # Action term: -log p(a-1 | o-1, z), the action net reading [o-1, z] (or z alone).
        reads_observation = self.decoder_reads_observation
        action_input = np.concatenate([opponent_observation, z], axis=1) if reads_observation else z
        action_pass = self.action_net.forward(action_input)
        dist = _categoricals(action_pass[-1], self.opponent_action_sizes)
        action_term = -float(_chosen(dist.log_probs, opponent_action).mean())
        action_weight = np.float32(self.config.action_reconstruction_weight * inv_rows)
        d_action_input = self.action_net.backward(
            _minus_one_hot_plus_probs(dist.probs, opponent_action) * action_weight,
            action_pass,
            input_grad=True,
        )
        assert d_action_input is not None
        dz += d_action_input[:, opponent_observation.shape[1] :] if reads_observation else d_action_input

        mmd, d_mmd = self._mmd(z, noise.prior)
        dz += np.float32(self.config.mmd_weight) * d_mmd
        if not self.config.vae_replay_trains_encoder:
            dz[:chunk_rows].reshape(chunk.action.shape[0], -1, latent)[:, current_copies:] = 0.0

        d_gaussian = np.empty((rows, 2 * latent), np.float32)
        d_gaussian[:, :latent] = dz
        d_gaussian[:, latent:] = dz * noise.epsilon * np.float32(0.5) * sigma
        d_features = self.gaussian.backward(d_gaussian, features)
        assert d_features is not None
        d_features *= features > 0
        d_hidden = self.hidden.backward(d_features, hidden)
        assert d_hidden is not None
        assert chunk.encoder_input is not None
        self._lstm_backward(
            chunk.encoder_input,
            chunk.episode_start,
            record,
            d_hidden[:chunk_rows].reshape(record.hidden.shape),
        )
        if replayed is not None and step_pass is not None:
            # No state was reset within a replayed step: its stored state is the one after any reset.
            self._lstm_backward(
                replayed.encoder_input[None],
                np.zeros((1, rows - chunk_rows), np.bool_),
                step_pass,
                d_hidden[chunk_rows:][None],
                accumulate=True,
            )
        total = (
            observation_term
            + self.config.action_reconstruction_weight * action_term
            + self.config.mmd_weight * mmd
        )
        return np.array([observation_term, action_term, mmd, total], np.float32)

    def _mmd(self, z: Array, prior: Array) -> tuple[float, Array]:
        """Biased MMD estimate and its gradient in z, for the Gaussian or the IMQ kernel of r^2."""
        imq = self.config.mmd_kernel == 'imq'
        scale = np.float32(self.config.mmd_scale or (2 * z.shape[1] if imq else z.shape[1]))
        n, m = z.shape[0], prior.shape[0]
        both = np.concatenate([z, prior])
        norms = (both * both).sum(axis=1)
        # Only the rows of z: the gradient needs k(z, .), and the prior's own kernel k_pp, a
        # constant, only enters the logged value (taken over at most n prior draws when there are
        # more, which leaves the gradient exact and the logged value an estimate of the same MMD).
        kernel = z @ both.T
        kernel *= np.float32(-2.0)
        kernel += norms[:n, None]
        kernel += norms[None, :]
        np.maximum(kernel, np.float32(0.0), out=kernel)
        _kernel_of_squared(kernel, scale, imq)
        k_qq, k_qp = kernel[:, :n], kernel[:, n:]
        value = float(k_qq.mean() + _kernel_mean(prior[:n], scale, imq) - 2.0 * k_qp.mean())
        # dk/d(r^2) is -k/s (Gaussian) or -k^2/s (IMQ), so d/dz_a sum_b k(z_a, y_b) is
        # -2/s sum_b w_ab (z_a - y_b) with w = k or k^2; k_qq counts each pair twice.
        if imq:
            kernel *= kernel
        k_qq *= np.float32(2.0 / n**2)
        k_qp *= np.float32(-2.0 / (n * m))
        grad: Array = (z * kernel.sum(axis=1, keepdims=True) - kernel @ both) * np.float32(-2.0 / scale)
        return value, grad

    def _lstm_backward(
        self,
        encoder_input: Array,
        episode_start: NDArray[np.bool_],
        record: EncoderPass,
        d_hidden: Array,
        accumulate: bool = False,
    ) -> None:
        """Backpropagation through time over steps 0..T-1; nothing flows into the initial state.

        Writes the LSTM's gradients, or adds to them with ``accumulate``.
        """
        size = self.lstm_size
        steps, copies = d_hidden.shape[:2]
        keep = ~episode_start[:steps, :, None]
        one = np.float32(1.0)
        # The local derivatives need no recursion: all steps at once, before the loop.
        gates = record.gates.reshape(steps, copies, 4, size)
        i, f, g, o = gates[:, :, 0], gates[:, :, 1], gates[:, :, 2], gates[:, :, 3]
        tanh_c = np.tanh(record.cell)
        local = np.empty_like(gates)  # d(pre-activation) per unit of dc (i, f, g) or of dh (o)
        local[:, :, 0] = g * i * (one - i)
        local[:, :, 1] = record.previous_cell * f * (one - f)
        local[:, :, 2] = i * (one - g * g)
        local[:, :, 3] = tanh_c * o * (one - o)
        cell_from_hidden = o * (one - tanh_c * tanh_c)  # dc/dh through h = o tanh(c)
        carry = f * keep  # dc_{t-1}/dc_t, zero across an episode start
        d_gates = np.empty_like(gates)
        # W_hh as stored, (4H, H) column-major: BLAS reads it transposed at no cost, where a
        # row-major copy of it per update took longer than the T products themselves.
        w_hh = self.w_hh
        dh = d_hidden[steps - 1]
        dc = dh * cell_from_hidden[steps - 1]
        for t in range(steps - 1, -1, -1):
            if t < steps - 1:
                # Through the reset at step t+1: a zeroed state passes no gradient back.
                dh = d_hidden[t] + (d_gates[t + 1].reshape(copies, 4 * size) @ w_hh) * keep[t + 1]
                dc = dc * carry[t + 1] + dh * cell_from_hidden[t]
            np.multiply(local[t, :, :3], dc[:, None, :], out=d_gates[t, :, :3])
            np.multiply(local[t, :, 3], dh, out=d_gates[t, :, 3])
        flat = d_gates.reshape(steps * copies, 4 * size)
        step_input = self.acting.scaled(encoder_input[:steps].reshape(steps * copies, -1))
        previous_hidden = record.previous_hidden.reshape(steps * copies, size)
        if accumulate:
            w_ih_grad, w_hh_grad = self.w_ih_grad.T, self.w_hh_grad.T  # views, (in, 4H) row-major
            w_ih_grad += step_input.T @ flat
            w_hh_grad += previous_hidden.T @ flat
            self.b_ih_grad += flat.sum(axis=0)
        else:
            np.matmul(step_input.T, flat, out=self.w_ih_grad.T)
            np.matmul(previous_hidden.T, flat, out=self.w_hh_grad.T)
            np.sum(flat, axis=0, out=self.b_ih_grad)
        self.b_hh_grad[:] = self.b_ih_grad


class ActingRecord(NamedTuple):
    """The acting forward pass over a chunk's steps 0..T-1, time-major, as the update reuses it."""

    model_revision: int
    """:attr:`~liom_agent_node.agent_model.AgentModel.revision` of the weights that computed it."""
    previous_hidden: Array | None
    """(T, E, lstm_size), after the episode-start resets; ``None`` without an encoder (also below)."""
    previous_cell: Array | None
    gates: Array | None
    """(T, E, 4 lstm_size) gate activations."""
    cell: Array | None
    """(T, E, lstm_size) cell state after each step."""
    hidden: Array | None
    """(T, E, lstm_size) LSTM output of each step."""
    features: Array | None
    gaussian: Array | None
    """(T, E, 2 latent_dim): [mu, log sigma^2]."""
    policy_layers: tuple[Array, Array, Array]
    """(T, E, width) input of each actor-critic layer."""
    policy_output: Array
    """(T, E, sum(action_sizes) + 1): logits, then value."""


class EncoderPass(NamedTuple):
    """The encoder's forward pass over a chunk's steps 0..T-1, time-major, (T, E, ...) each."""

    previous_hidden: Array
    """LSTM hidden state each step started from, after the episode-start resets."""
    previous_cell: Array
    gates: Array
    cell: Array
    hidden: Array
    features: Array
    gaussian: Array


def _encoder_pass(record: ActingRecord) -> EncoderPass:
    """The encoder part of an acting record (of a model with an opponent encoder)."""
    parts = (
        record.previous_hidden,
        record.previous_cell,
        record.gates,
        record.cell,
        record.hidden,
        record.features,
        record.gaussian,
    )
    present = [part for part in parts if part is not None]
    if len(present) != len(parts):
        msg = 'the acting record has no encoder pass'
        raise ValueError(msg)
    return EncoderPass(*present)


def _join_copies(first: EncoderPass, second: EncoderPass) -> EncoderPass:
    """Two encoder passes of the same length side by side, as one of all their copies."""
    return EncoderPass(*(np.concatenate(pair, axis=1) for pair in zip(first, second, strict=True)))


def _copies_from(chunk: ChunkArrays, start: int) -> ChunkArrays:
    """The chunk's copies ``start`` and after."""
    state = chunk.initial_state
    return ChunkArrays(
        encoder_input=None if chunk.encoder_input is None else chunk.encoder_input[:, start:],
        observation=chunk.observation[:, start:],
        episode_start=chunk.episode_start[:, start:],
        action=chunk.action[:, start:],
        opponent_observation=chunk.opponent_observation[:, start:],
        opponent_action=chunk.opponent_action[:, start:],
        initial_state=None if state is None else (state[0][start:], state[1][start:]),
    )


def _stack(parts: list[Array | None]) -> Array | None:
    present = [part for part in parts if part is not None]
    return stack_steps(present) if present else None


def record_acting(outputs: Sequence[ActingOutput], model_revision: int) -> ActingRecord:
    """Stack traced acting steps (``NumpyActing.step(..., trace=True)``) into a record."""
    traces = [out.trace for out in outputs]
    if any(trace is None for trace in traces):
        msg = 'every acting step must have been traced to be recorded'
        raise ValueError(msg)
    steps = [trace for trace in traces if trace is not None]
    policy = tuple(stack_steps([trace.policy_layers[k] for trace in steps]) for k in range(3))
    return ActingRecord(
        model_revision,
        _stack([trace.previous_hidden for trace in steps]),
        _stack([trace.previous_cell for trace in steps]),
        _stack([trace.gates for trace in steps]),
        _stack([out.cell for out in outputs]),
        _stack([out.hidden for out in outputs]),
        _stack([trace.features for trace in steps]),
        _stack([trace.gaussian for trace in steps]),
        (policy[0], policy[1], policy[2]),
        stack_steps([trace.policy_output for trace in steps]),
    )


def _kernel_of_squared(squared: Array, scale: np.float32, imq: bool) -> None:
    """Turn squared distances into kernel values in place: s / (s + r^2) or exp(-r^2 / s)."""
    if imq:
        squared += scale
        np.divide(scale, squared, out=squared)
    else:
        squared *= np.float32(-1.0) / scale
        np.exp(squared, out=squared)


def _kernel_mean(samples: Array, scale: np.float32, imq: bool) -> float:
    """Mean of the kernel over every pair of ``samples`` (diagonal included)."""
    norms = (samples * samples).sum(axis=1)
    squared = norms[:, None] + norms[None, :] - np.float32(2.0) * (samples @ samples.T)
    np.maximum(squared, np.float32(0.0), out=squared)
    _kernel_of_squared(squared, scale, imq)
    return float(squared.mean())
