"""The recurrent encoder q_w(z | history): the opponent model that runs at execution time.

Paper §4 and Appendix D: one LSTM (128) over the per-step input, a linear layer with ReLU (128),
and the mean and log-variance of a diagonal Gaussian over the latent z. What the per-step input
holds is the caller's choice (LIOM: the controlled agent's o1,t, onehot(a1,t-1), r1,t-1; see
:mod:`liom_agent_node.local_inputs`); the encoder only sees a vector, which it multiplies by
its ``input_scale`` before the LSTM's first product.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import torch
from torch import Tensor, nn

__all__ = ['EncoderOutput', 'EncoderState', 'OpponentEncoder', 'reset_rows']


class EncoderState(NamedTuple):
    """LSTM hidden and cell state, each (batch, lstm_size)."""

    hidden: Tensor
    cell: Tensor


class EncoderOutput(NamedTuple):
    """Parameters of q(z_t | history up to t)."""

    mean: Tensor
    """mu(z_t), (..., latent_dim)."""
    log_variance: Tensor
    """log sigma^2(z_t), (..., latent_dim)."""


class OpponentEncoder(nn.Module):
    """LSTM -> Linear+ReLU -> (mean, log-variance) of the latent opponent representation."""

    def __init__(
        self,
        input_dim: int,
        latent_dim: int,
        lstm_size: int = 128,
        hidden_size: int = 128,
        input_scale: float = 1.0,
    ) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.latent_dim = latent_dim
        self.lstm_size = lstm_size
        # A fixed factor, not a weight: under Adam it raises the input weights' initial scale and
        # their step in pre-activation units alike (results/README.md, "sl_input_scale").
        self.input_scale = input_scale
        # One nn.LSTM serves both uses: whole chunks in training (its fused sequence kernel, about
        # twice as fast forward+backward as a loop of cells) and single steps while acting
        # (torch.lstm_cell on the same weights, a third of the cost of a length-1 sequence).
        self.lstm = nn.LSTM(input_dim, lstm_size)
        self.hidden = nn.Linear(lstm_size, hidden_size)
        # Mean and log-variance come out of one matrix product and are split afterwards.
        self.gaussian = nn.Linear(hidden_size, 2 * latent_dim)

    def initial_state(self, batch: int) -> EncoderState:
        """The state at an episode start: zeros (the posterior starts uninformed)."""
        zeros = torch.zeros(batch, self.lstm_size)
        return EncoderState(zeros, zeros.clone())

    def recur(self, step_input: Tensor, state: EncoderState) -> EncoderState:
        """Advance the LSTM by one step; ``step_input`` is (batch, input_dim)."""
        weight_ih, weight_hh, bias_ih, bias_hh = self.lstm.all_weights[0]
        hidden, cell = torch.lstm_cell(self.scaled(step_input), state, weight_ih, weight_hh, bias_ih, bias_hh)
        return EncoderState(hidden, cell)

    def scaled(self, step_input: Tensor) -> Tensor:
        """What the LSTM reads of a per-step input: the input times :attr:`input_scale`."""
        return step_input if self.input_scale == 1.0 else step_input * self.input_scale

    def gaussian_parameters(self, hidden: Tensor) -> EncoderOutput:
        """Mean and log-variance from LSTM outputs of any leading shape (..., lstm_size)."""
        mean, log_variance = self.gaussian(torch.relu(self.hidden(hidden))).chunk(2, dim=-1)
        return EncoderOutput(mean, log_variance)

    def forward(self, step_input: Tensor, state: EncoderState) -> tuple[EncoderOutput, EncoderState]:
        """One step: the Gaussian q(z_t | ...) and the state to carry to step t+1."""
        state = self.recur(step_input, state)
        return self.gaussian_parameters(state.hidden), state

    def sequence(
        self, step_inputs: Tensor, episode_start: Tensor, state: EncoderState
    ) -> tuple[EncoderOutput, EncoderState]:
        """Run over a time-major chunk, zeroing each row's state before the first step of an episode.

        Args:
            step_inputs: (T, batch, input_dim).
            episode_start: (T, batch) bool; True where step t is the first of an episode.
            state: The state before step 0.

        Returns:
            q(z_t | ...) for every step, (T, batch, latent_dim) each, and the state after step T-1.
            Gradients flow through the whole chunk (truncated BPTT when ``state`` is detached).
        """
        keep = (~episode_start).to(step_inputs.dtype).unsqueeze(-1)
        step_inputs = self.scaled(step_inputs)
        # The LSTM runs uninterrupted between the steps at which some row starts an episode.
        cuts = [
            0,
            *(torch.nonzero(episode_start[1:].any(dim=1)).flatten() + 1).tolist(),
            step_inputs.shape[0],
        ]
        outputs = []
        for begin, end in itertools.pairwise(cuts):
            state = reset_rows(state, keep[begin])
            out, (hidden, cell) = self.lstm(step_inputs[begin:end], (state.hidden[None], state.cell[None]))
            outputs.append(out)
            state = EncoderState(hidden[0], cell[0])
        hidden_sequence = outputs[0] if len(outputs) == 1 else torch.cat(outputs)
        return self.gaussian_parameters(hidden_sequence), state


def reset_rows(state: EncoderState, keep: Tensor) -> EncoderState:
    """Zero the state of rows where ``keep`` (batch, 1) is 0: those rows start a new episode."""
    return EncoderState(state.hidden * keep, state.cell * keep)
