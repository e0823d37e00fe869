"""The opponent encoder: whole-chunk sequences agree with single steps, resets cut the history."""

from __future__ import annotations

import pytest
import torch

from liom_agent_node.encoder import EncoderState, OpponentEncoder, reset_rows

T, B, INPUT, LATENT = 6, 4, 7, 3

# Row 0 starts at t=0 only, row 1 at t=0 and mid-chunk at t=3, row 2 mid-chunk at t=2,
# row 3 never (it continues the episode of the incoming state).
STARTS = torch.tensor(
    [
        [True, True, False, False],
        [False, False, False, False],
        [False, False, True, False],
        [False, True, False, False],
        [False, False, False, False],
        [False, False, False, False],
    ]
)


def make_encoder(seed: int = 0) -> OpponentEncoder:
    torch.manual_seed(seed)
    return OpponentEncoder(INPUT, LATENT, lstm_size=16, hidden_size=12)


def random_state(batch: int = B, size: int = 16, seed: int = 1) -> EncoderState:
    generator = torch.Generator().manual_seed(seed)
    return EncoderState(
        torch.randn(batch, size, generator=generator), torch.randn(batch, size, generator=generator)
    )


def random_inputs(seed: int = 2) -> torch.Tensor:
    return torch.randn(T, B, INPUT, generator=torch.Generator().manual_seed(seed))


def stepwise(
    encoder: OpponentEncoder, inputs: torch.Tensor, starts: torch.Tensor, state: EncoderState
) -> tuple[torch.Tensor, torch.Tensor, EncoderState]:
    """Reference: one forward() per step, zeroing the state by hand where an episode starts."""
    means, log_variances = [], []
    for t in range(inputs.shape[0]):
        keep = (~starts[t]).float()[:, None]
        state = EncoderState(state.hidden * keep, state.cell * keep)
        out, state = encoder(inputs[t], state)
        means.append(out.mean)
        log_variances.append(out.log_variance)
    return torch.stack(means), torch.stack(log_variances), state


def test_initial_state_is_zero():
    state = make_encoder().initial_state(3)
    assert state.hidden.shape == state.cell.shape == (3, 16)
    assert not state.hidden.any()
    assert not state.cell.any()
    assert state.hidden.data_ptr() != state.cell.data_ptr()


@pytest.mark.parametrize('scale', [0.5, 10.0])
def test_the_encoder_reads_its_input_times_the_input_scale(scale):
    plain = make_encoder()
    torch.manual_seed(0)
    scaled = OpponentEncoder(INPUT, LATENT, lstm_size=16, hidden_size=12, input_scale=scale)
    inputs, state = random_inputs(), random_state()
    with torch.no_grad():
        want, _ = plain.sequence(inputs * scale, STARTS, state)
        got, _ = scaled.sequence(inputs, STARTS, state)
        unscaled, _ = plain.sequence(inputs, STARTS, state)
        step_want, _ = plain(inputs[0] * scale, state)
        step_got, _ = scaled(inputs[0], state)
    torch.testing.assert_close(got.mean, want.mean)
    torch.testing.assert_close(got.log_variance, want.log_variance)
    torch.testing.assert_close(step_got.mean, step_want.mean)
    assert not torch.allclose(got.mean, unscaled.mean, atol=1e-4)


def test_step_shapes():
    encoder = make_encoder()
    out, state = encoder(torch.randn(B, INPUT), encoder.initial_state(B))
    assert out.mean.shape == out.log_variance.shape == (B, LATENT)
    assert state.hidden.shape == (B, 16)


@pytest.mark.parametrize(
    'starts',
    [STARTS, torch.zeros(T, B, dtype=torch.bool), torch.ones(T, B, dtype=torch.bool)],
    ids=['mixed', 'no-starts', 'all-starts'],
)
def test_sequence_equals_stepping(starts):
    encoder = make_encoder()
    inputs = random_inputs()
    state = random_state()
    with torch.no_grad():
        out, final = encoder.sequence(inputs, starts, state)
        means, log_variances, reference = stepwise(encoder, inputs, starts, state)
    assert out.mean.shape == out.log_variance.shape == (T, B, LATENT)
    torch.testing.assert_close(out.mean, means, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.log_variance, log_variances, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(final.hidden, reference.hidden, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(final.cell, reference.cell, atol=1e-5, rtol=1e-5)


def test_sequence_without_resets_depends_on_the_incoming_state():
    # Guards the reset tests below: a nonzero state does change the outputs.
    encoder = make_encoder()
    inputs = random_inputs()
    no_starts = torch.zeros(T, B, dtype=torch.bool)
    with torch.no_grad():
        carried, _ = encoder.sequence(inputs, no_starts, random_state())
        fresh, _ = encoder.sequence(inputs, no_starts, encoder.initial_state(B))
    assert not torch.allclose(carried.mean[0], fresh.mean[0], atol=1e-4)


@pytest.mark.parametrize(('row', 'start'), [(0, 0), (1, 3), (2, 2)])
def test_reset_forgets_the_history_before_it(row, start):
    encoder = make_encoder()
    inputs = random_inputs()
    with torch.no_grad():
        out, final = encoder.sequence(inputs, STARTS, random_state())
        alone, alone_final = encoder.sequence(
            inputs[start:, row : row + 1],
            torch.zeros(T - start, 1, dtype=torch.bool),
            encoder.initial_state(1),
        )
    torch.testing.assert_close(out.mean[start:, row], alone.mean[:, 0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.log_variance[start:, row], alone.log_variance[:, 0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(final.hidden[row], alone_final.hidden[0], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(('row', 'start'), [(1, 3), (2, 2)])
def test_inputs_before_a_reset_do_not_change_what_follows(row, start):
    encoder = make_encoder()
    inputs = random_inputs()
    changed = inputs.clone()
    changed[:start, row] += 5.0
    with torch.no_grad():
        out, _ = encoder.sequence(inputs, STARTS, random_state())
        other, _ = encoder.sequence(changed, STARTS, random_state())
    # Before the reset the change shows; from the reset on it does not.
    assert not torch.allclose(out.mean[start - 1, row], other.mean[start - 1, row], atol=1e-4)
    torch.testing.assert_close(out.mean[start:, row], other.mean[start:, row], atol=1e-6, rtol=1e-6)
    # Other rows are untouched throughout.
    rows = [r for r in range(B) if r != row]
    torch.testing.assert_close(out.mean[:, rows], other.mean[:, rows], atol=1e-6, rtol=1e-6)


def test_gradients_flow_through_the_chunk_and_stop_at_resets():
    encoder = make_encoder()
    inputs = random_inputs().requires_grad_(True)
    hidden, cell = random_state()
    state = EncoderState(hidden.requires_grad_(True), cell.requires_grad_(True))
    out, _ = encoder.sequence(inputs, STARTS, state)
    out.mean[-1].sum().backward()
    grad = inputs.grad
    assert grad is not None
    # Row 3 never resets: the last step's mean depends on the first step's input and on the incoming state.
    assert grad[0, 3].abs().sum() > 0
    assert state.hidden.grad is not None
    assert state.hidden.grad[3].abs().sum() > 0
    # Row 0 starts at t=0 only: every step of the chunk is in its history.
    assert grad[0, 0].abs().sum() > 0
    # Row 1 restarts at t=3, row 2 at t=2: exactly nothing flows to their earlier inputs or the old state.
    for row, start in [(1, 3), (2, 2)]:
        assert torch.equal(grad[:start, row], torch.zeros_like(grad[:start, row])), row
        assert grad[start, row].abs().sum() > 0, row
    for row in (0, 1, 2):
        assert not state.hidden.grad[row].any(), row
        assert state.cell.grad is not None
        assert not state.cell.grad[row].any(), row


def test_reset_rows_zeroes_only_the_rows_that_start():
    state = random_state()
    keep = torch.tensor([[1.0], [0.0], [1.0], [0.0]])
    reset = reset_rows(state, keep)
    for row in range(B):
        if keep[row, 0]:
            assert torch.equal(reset.hidden[row], state.hidden[row])
            assert torch.equal(reset.cell[row], state.cell[row])
        else:
            assert not reset.hidden[row].any()
            assert not reset.cell[row].any()
