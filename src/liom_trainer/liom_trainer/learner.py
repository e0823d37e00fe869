"""One update of LIOM / FIOM / NOM from a time-major chunk of experience (Algorithm 1's inner step).

The chunk is plain data (what the in-process rollout, the ROS topics or a bag provide); the update
recomputes the encoder over the chunk from its initial state (truncated BPTT), runs the policy on
[o1, mu(z)] with mu detached, and takes one optimiser step on the A2C loss (8) plus the VAE loss
(9). The two losses touch disjoint parameters (no RL gradient reaches the encoder, no VAE gradient
reaches the policy), so one backward pass gives each its own gradient; each set is clipped to its
own norm and stepped with its own learning rate by one fused Adam.

The gradient is computed by hand in NumPy (:mod:`liom_trainer.gradients`, an accelerator) where
that covers the configuration, else by autograd on :meth:`Learner.loss`, the definition.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.distributions import MultiCategorical
from liom_agent_node.encoder import EncoderOutput, EncoderState, OpponentEncoder, reset_rows
from liom_trainer.config import TrainConfig
from liom_trainer.decoder import OpponentDecoder
from liom_trainer.gradients import (
    ActingRecord,
    AdvantageFn,
    ChunkArrays,
    HandGradients,
    Noise,
    StepArrays,
    hand_gradient_gap,
)
from liom_trainer.losses import a2c_loss, generalized_advantages, vae_loss
from liom_trainer.normalization import ReturnStatistics, RewardScaler
from liom_trainer.optimizer import FlatAdam, ParameterGroup

__all__ = [
    'METRICS',
    'A2CTargets',
    'Chunk',
    'Learner',
    'ReplayedSteps',
    'chunk_arrays',
    'concatenate_copies',
    'step_arrays',
]

Array = NDArray[np.float32]

METRICS = (
    'policy_loss',
    'value_loss',
    'entropy',
    'observation_reconstruction',
    'action_reconstruction',
    'mmd',
    'vae_loss',
)
"""Names of the per-update metrics, in the order :meth:`Learner.update` returns them."""


@dataclass
class Chunk:
    """T steps of E copies, time-major, plus the step after them for the bootstrap value."""

    encoder_input: Tensor | None
    """Encoder's per-step input, (T+1, E, input_dim); ``None`` without an opponent model."""
    observation: Tensor
    """o1,t, (T+1, E, observation_dim)."""
    episode_start: Tensor
    """Step t is an episode's first: the encoder state is zeroed before it, (T+1, E) bool."""
    action: Tensor
    """a1,t, (T, E, components) int64."""
    reward: Tensor
    """r1,t, (T, E)."""
    done: Tensor
    """The episode ended with step t (terminated or truncated), (T, E) bool."""
    truncation_value: Tensor
    """V(final observation) where step t truncated the episode and it is bootstrapped, else 0; (T, E).
    In the value head's units: normalised returns when the learner normalises them."""
    truncated: Tensor
    """Step t truncated its episode and is bootstrapped from ``truncation_value``, (T, E) bool."""
    opponent_observation: Tensor
    """o-1,t, the decoder's target and its action head's input, (T, E, opponent_observation_dim)."""
    opponent_action: Tensor
    """a-1,t, the decoder's target, (T, E, opponent_components) int64."""
    initial_state: EncoderState | None
    """Encoder state before step 0 (no gradient flows into it)."""
    acting: ActingRecord | None = None
    """The acting forward pass of steps 0..T-1, if the data source recorded it (in-process rollouts);
    the update reuses it when it was computed with the current weights."""


class ReplayedSteps(NamedTuple):
    """Single steps of earlier chunks for the VAE loss (9), each from the encoder state it had then.

    (N, ...) each (``vae_replay_steps``). The encoder runs one step from the stored state, so a
    row costs one step where a replayed chunk's row costs a recurrence over the whole chunk.
    """

    encoder_input: Tensor
    """The step's encoder input, (N, input_dim)."""
    hidden: Tensor
    """LSTM hidden state before the step (after the episode-start reset), (N, lstm_size)."""
    cell: Tensor
    """LSTM cell state before the step, (N, lstm_size)."""
    opponent_observation: Tensor
    """o-1 of the step, (N, opponent_observation_dim)."""
    opponent_action: Tensor
    """a-1 of the step, (N, opponent_components) int64."""


class StepReplay:
    """The steps of the last ``capacity`` chunks, as rows, for drawing :class:`ReplayedSteps`.

    Rows are held in one preallocated tensor per field, overwritten oldest first, so that a draw
    is one gather per field whatever its size.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._rows: ReplayedSteps | None = None
        self._chunk_rows = 0
        self._added = 0

    def __len__(self) -> int:
        """Chunks held."""
        return min(self._added, self.capacity)

    def add(self, steps: ReplayedSteps) -> None:
        """Keep one chunk's steps, dropping the oldest chunk's when full."""
        count = steps.encoder_input.shape[0]
        if self._rows is None:
            self._chunk_rows = count
            self._rows = ReplayedSteps(
                *(torch.empty((self.capacity * count, *part.shape[1:]), dtype=part.dtype) for part in steps)
            )
        elif count != self._chunk_rows:
            msg = f'every chunk must hold {self._chunk_rows} steps for the step replay, got {count}'
            raise ValueError(msg)
        at = (self._added % self.capacity) * count
        for store, part in zip(self._rows, steps, strict=True):
            store[at : at + count] = part
        self._added += 1

    def stored(self) -> ReplayedSteps:
        """Every row held (in storage order, not by age); refused before the first chunk."""
        if self._rows is None:
            msg = 'the step replay holds nothing yet'
            raise ValueError(msg)
        held = len(self) * self._chunk_rows
        return ReplayedSteps(*(part[:held] for part in self._rows))

    def draw(self, count: int, generator: torch.Generator) -> ReplayedSteps:
        """``count`` rows drawn uniformly with replacement."""
        index = torch.randint(len(self) * self._chunk_rows, (count,), generator=generator)
        return ReplayedSteps(*(part.index_select(0, index) for part in self.stored()))

    def clear(self) -> None:
        """Forget every chunk."""
        self._rows, self._chunk_rows, self._added = None, 0, 0


class A2CTargets(NamedTuple):
    """What the A2C loss (8) regresses and weights, for one chunk."""

    advantage: Array
    """GAE advantage, (T, E), in the value head's units."""
    returns: Array
    """The value target of each step, (T, E), in the value head's units."""
    statistics: ReturnStatistics | None
    """The return statistics after this chunk (``None`` without return normalisation)."""
    scaler: RewardScaler | None
    """The reward scaler after this chunk (``None`` without reward normalisation)."""


class Learner:
    """The parameters of one agent (encoder, policy, decoder), their optimiser, and the update."""

    def __init__(
        self,
        model: AgentModel,
        decoder: OpponentDecoder | None,
        config: TrainConfig,
        generator: torch.Generator,
    ) -> None:
        if (model.encoder is None) != (decoder is None):
            msg = 'an opponent model needs both its encoder and its decoder'
            raise ValueError(msg)
        self.model = model
        self.decoder = decoder
        self.config = config
        self.generator = generator
        groups = [
            ParameterGroup(list(model.policy.parameters()), config.a2c_learning_rate, config.max_grad_norm)
        ]
        if model.encoder is not None and decoder is not None:
            vae_parts = (
                [list(model.encoder.parameters()), list(decoder.parameters())]
                if config.separate_vae_clipping
                else [[*model.encoder.parameters(), *decoder.parameters()]]
            )
            groups += [
                ParameterGroup(part, config.vae_learning_rate, config.max_grad_norm, config.vae_adam_beta1)
                for part in vae_parts
            ]
        self.optimizer = FlatAdam(groups, eps=config.adam_eps)
        self.vae_history: deque[Chunk] = deque(maxlen=config.vae_replay_capacity)
        """Recent chunks the VAE batches draw from (``vae_replay``); see :meth:`vae_batch`."""
        self.step_history = StepReplay(config.vae_replay_capacity)
        """The steps of recent chunks (``vae_replay_steps``); see :meth:`replay_steps`."""
        self.return_statistics = ReturnStatistics() if config.return_normalization else None
        """Running statistics of the value targets (``None``: the critic predicts raw returns)."""
        self.reward_scaler = RewardScaler() if config.reward_normalization else None
        """Scale of the rewards the A2C loss sees (``None``: ``reward_scale`` alone)."""
        gap = hand_gradient_gap(config)
        if config.gradients == 'hand' and gap is not None:
            msg = f'gradients=hand does not cover this configuration ({gap}); use auto or autograd'
            raise ValueError(msg)
        self.hand_gradients = (
            HandGradients(model, decoder, config) if config.gradients != 'autograd' and gap is None else None
        )
        """The NumPy gradient, or ``None`` when autograd computes every update."""

    @property
    def opponent_widths(self) -> tuple[int, int] | None:
        """The opponent's observation width and action components (``None``: no decoder)."""
        if self.decoder is None:
            return None
        return self.decoder.opponent_observation_dim, len(self.decoder.opponent_action_sizes)

    def modules(self) -> dict[str, nn.Module]:
        """The trained modules by checkpoint prefix."""
        out: dict[str, nn.Module] = {'model': self.model}
        if self.decoder is not None:
            out['decoder'] = self.decoder
        return out

    def embed(self, chunk: Chunk) -> EncoderOutput | None:
        """q(z_t | ...) at every step of the chunk, (T+1, E, latent_dim), with gradient."""
        encoder = self.model.encoder
        if encoder is None:
            return None
        if chunk.encoder_input is None or chunk.initial_state is None:
            msg = 'the chunk has no encoder input or initial state for the opponent model'
            raise ValueError(msg)
        embedding, _ = encoder.sequence(chunk.encoder_input, chunk.episode_start, chunk.initial_state)
        return embedding

    def draw_noise(self, rows: int) -> Noise | None:
        """The VAE loss's random draws for ``rows`` steps (``None`` without an opponent model).

        The prior draws for the MMD number ``mmd_prior_samples`` (at least ``rows``): eq. (3)
        leaves their number open, and each update draws them afresh, so their count sets how
        much the estimate's gradient jitters the encoder from one update to the next.
        """
        if self.model.encoder is None:
            return None
        latent = self.model.config.latent_dim
        epsilon = torch.randn((rows, latent), generator=self.generator).numpy()
        prior_rows = max(rows, self.config.mmd_prior_samples)
        prior = torch.randn((prior_rows, latent), generator=self.generator).numpy()
        if not self.config.latent_sampling:
            epsilon[...] = 0.0  # z = mu; drawn all the same, so the prior draws stay the same stream
        return Noise(epsilon, prior)

    def a2c_targets(self, chunk: Chunk, value: Array, next_value: Array) -> A2CTargets:
        """GAE advantages and value targets of the chunk, given the value head's V of steps 0..T-1 and T.

        With return normalisation the head's values are first mapped back to reward units; the
        targets are the returns standardised by the statistics updated with them, and the
        advantage is that target minus the head's value (the authors' ``storage.py``). The
        statistics are returned, not stored: :meth:`update` keeps them once the step is taken.
        """
        config = self.config
        statistics = self.return_statistics
        truncation_value = chunk.truncation_value.numpy()
        raw_value, raw_next_value = value, next_value
        if statistics is not None:
            raw_value, raw_next_value = statistics.restore(value), statistics.restore(next_value)
            truncation_value = np.where(chunk.truncated.numpy(), statistics.restore(truncation_value), 0.0)
        reward: Array = chunk.reward.numpy() * np.float32(config.reward_scale)
        scaler = self.reward_scaler
        if scaler is not None:
            scaler = scaler.updated(reward, chunk.episode_start.numpy()[:-1], config.gamma)
            reward = reward / np.float32(scaler.scale)
        # A time-limit truncation is bootstrapped from the value of the episode's last observation.
        bootstrapped: Array = (reward + config.gamma * truncation_value).astype(np.float32)
        advantage = generalized_advantages(
            bootstrapped, raw_value, raw_next_value, chunk.done.numpy(), config.gamma, config.gae_lambda
        )
        returns = advantage + raw_value
        if statistics is not None:
            statistics = statistics.updated(returns)
            returns = statistics.standardise(returns)
            advantage = returns - value
        if config.normalize_advantage:
            advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
        return A2CTargets(advantage.astype(np.float32), returns.astype(np.float32), statistics, scaler)

    def restart_episodes(self) -> None:
        """Forget what spans episodes, for a data source that starts every copy afresh.

        The VAE replay's chunks and the reward scaler's running returns go; statistics stay.
        The in-process trainer calls it at each segment, so a resumed run is exact.
        """
        self.vae_history.clear()
        self.step_history.clear()
        if self.reward_scaler is not None:
            self.reward_scaler = self.reward_scaler.restarted()

    def vae_batch(self, chunk: Chunk) -> Chunk:
        """The chunk the VAE loss (9) is computed on: ``chunk``, and ``vae_replay`` earlier ones.

        The earlier chunks are drawn uniformly (with replacement, by the learner's generator)
        from the last ``vae_replay_capacity`` chunks and appended as more copies. Algorithm 1
        computes (9) on the current chunk alone; its 5 steps of 10 copies hold about 10 distinct
        situations, so consecutive updates see nearly the same data (see the trainer README,
        "When LIOM's encoder learns who the opponent is"). The encoder state each earlier chunk
        starts from is the one acting had then. The VAE loss does not depend on the policy, so
        earlier data is as valid a target as the current chunk's.
        """
        if self.config.vae_replay == 0 or self.model.encoder is None:
            return chunk
        earlier = list(self.vae_history)
        self.vae_history.append(replace(chunk, acting=None))  # the acting record is not needed again
        if not earlier:
            return chunk
        picks = torch.randint(len(earlier), (self.config.vae_replay,), generator=self.generator)
        return concatenate_copies([chunk, *(earlier[int(i)] for i in picks)])

    def replay_steps(self, chunk: Chunk) -> ReplayedSteps | None:
        """``vae_replay_steps`` single steps of earlier chunks for the VAE loss (9); keeps ``chunk``'s.

        Each is drawn uniformly (with replacement, by the learner's generator) from the steps of
        the last ``vae_replay_capacity`` chunks. A replayed chunk (``vae_replay``) brings about
        one situation per copy in all of its steps; single steps from many chunks bring as many
        situations as rows. Each step starts from the encoder state it had when its chunk was
        first used (the weights of that update): the encoder's gradient goes through that step alone.
        """
        encoder = self.model.encoder
        count = self.config.vae_replay_steps
        if count == 0 or encoder is None:
            return None
        empty = len(self.step_history) == 0
        drawn = None if empty else self.step_history.draw(count, self.generator)
        self.step_history.add(self._steps_of(chunk, encoder))
        return drawn

    def _steps_of(self, chunk: Chunk, encoder: OpponentEncoder) -> ReplayedSteps:
        """Every step of ``chunk`` as a row, with the encoder state before it under today's weights.

        The states are the acting record's where it was computed with these weights.
        """
        if chunk.encoder_input is None or chunk.initial_state is None:
            msg = 'the chunk has no encoder input or initial state for the opponent model'
            raise ValueError(msg)
        steps, copies = chunk.action.shape[:2]
        record = chunk.acting
        if (
            record is not None
            and record.model_revision == self.model.revision
            and record.previous_hidden is not None
            and record.previous_cell is not None
        ):
            hidden_before = torch.from_numpy(record.previous_hidden)
            cell_before = torch.from_numpy(record.previous_cell)
        else:
            keep = (~chunk.episode_start).to(chunk.encoder_input.dtype).unsqueeze(-1)
            state = chunk.initial_state
            hidden, cell = [], []
            with torch.no_grad():
                for t in range(steps):
                    state = reset_rows(state, keep[t])
                    hidden.append(state.hidden)
                    cell.append(state.cell)
                    state = encoder.recur(chunk.encoder_input[t], state)
            hidden_before, cell_before = torch.stack(hidden), torch.stack(cell)

        def rows(x: Tensor) -> Tensor:
            return x.reshape(steps * copies, *x.shape[2:])

        return ReplayedSteps(
            rows(chunk.encoder_input[:steps]),
            rows(hidden_before),
            rows(cell_before),
            rows(chunk.opponent_observation),
            rows(chunk.opponent_action),
        )

    def loss(
        self,
        chunk: Chunk,
        noise: Noise | None,
        targets: AdvantageFn | None = None,
        vae_chunk: Chunk | None = None,
        replayed: ReplayedSteps | None = None,
    ) -> tuple[Tensor, Tensor]:
        """(8) + (9) with autograd, and the :data:`METRICS`: the definition the update follows.

        This form states the loss with the modules themselves: :meth:`update` differentiates it
        with autograd where the hand gradient (:mod:`liom_trainer.gradients`) does not cover the
        configuration, and the hand gradient is tested against it. ``targets`` maps the values
        to the A2C targets (default: :meth:`a2c_targets`); (9) is computed on ``vae_chunk``
        (default: ``chunk``) and the ``replayed`` steps after its rows, ``noise`` drawn for all.
        """
        config = self.config
        steps = chunk.action.shape[0]
        embedding = self.embed(chunk)
        logits, all_values = self.model.policy.logits_and_value(
            self.model.policy_input(chunk.observation, embedding)
        )
        logits, _ = logits.split([steps, 1])
        value, next_value = all_values.split([steps, 1])
        if targets is None:
            advantage, returns, _, _ = self.a2c_targets(
                chunk, value.detach().numpy(), next_value.detach().numpy()[0]
            )
        else:
            advantage, returns = targets(value.detach().numpy(), next_value.detach().numpy()[0])
        rl = a2c_loss(
            MultiCategorical(logits, self.model.config.action_sizes),
            chunk.action,
            value,
            torch.from_numpy(advantage),
            torch.from_numpy(returns),
            config.entropy_coef,
            config.value_coef,
            config.value_huber_delta,
        )
        total = rl.total
        zero = torch.zeros(())
        vae_terms = (zero, zero, zero, zero)
        vae_source, vae_embedding = chunk, embedding
        if vae_chunk is not None and vae_chunk is not chunk:
            vae_source, vae_embedding = vae_chunk, self.embed(vae_chunk)
        if vae_embedding is not None and self.decoder is not None and noise is not None:
            rows = steps * vae_source.action.shape[1]
            mean, log_variance = vae_embedding.mean[:steps], vae_embedding.log_variance[:steps]
            if not config.vae_replay_trains_encoder:
                # The earlier chunks' copies train the decoder alone.
                current = chunk.action.shape[1]
                mean = torch.cat([mean[:, :current], mean[:, current:].detach()], dim=1)
                log_variance = torch.cat(
                    [log_variance[:, :current], log_variance[:, current:].detach()], dim=1
                )
            mean = mean.reshape(rows, -1)
            log_variance = log_variance.reshape(rows, -1)
            opponent_observation = vae_source.opponent_observation.reshape(rows, -1)
            opponent_action = vae_source.opponent_action.reshape(rows, -1)
            if replayed is not None:
                encoder = self.model.encoder
                assert encoder is not None  # an embedding came from it
                state = encoder.recur(replayed.encoder_input, EncoderState(replayed.hidden, replayed.cell))
                step = encoder.gaussian_parameters(state.hidden)
                mean = torch.cat([mean, step.mean])
                log_variance = torch.cat([log_variance, step.log_variance])
                opponent_observation = torch.cat([opponent_observation, replayed.opponent_observation])
                opponent_action = torch.cat([opponent_action, replayed.opponent_action])
            if config.sigma_max > 0:
                log_variance = log_variance.clamp(max=2.0 * float(np.log(config.sigma_max)))
            z = mean + torch.exp(0.5 * log_variance) * torch.from_numpy(noise.epsilon)  # reparameterisation
            vae = vae_loss(
                self.decoder.observation(z),
                opponent_observation,
                self.decoder.action(opponent_observation, z),
                opponent_action,
                z,
                torch.from_numpy(noise.prior),
                config.mmd_weight,
                config.mmd_scale or None,
                config.action_reconstruction_weight,
                config.mmd_kernel,
            )
            total = total + vae.total
            vae_terms = (vae.observation_reconstruction, vae.action_reconstruction, vae.mmd, vae.total)
        return total, torch.stack([rl.policy_loss, rl.value_loss, rl.entropy, *vae_terms]).detach()

    def update(self, chunk: Chunk, train_policy: bool = True) -> NDArray[np.float64]:
        """One gradient step on (8) + (9); returns the :data:`METRICS`.

        With ``train_policy`` false only the opponent model (encoder and decoder) moves: training
        it offline from recorded data, whose actions another policy chose.
        """
        vae_chunk = self.vae_batch(chunk)
        replayed = self.replay_steps(chunk)
        steps, copies = vae_chunk.action.shape[:2]
        noise = self.draw_noise(steps * copies + (0 if replayed is None else replayed.hidden.shape[0]))
        kept: list[A2CTargets] = []

        def targets(value: Array, next_value: Array) -> tuple[Array, Array]:
            kept.append(self.a2c_targets(chunk, value, next_value))
            return kept[-1].advantage, kept[-1].returns

        if self.hand_gradients is not None:
            record = chunk.acting
            if record is not None and record.model_revision != self.model.revision:
                record = None  # computed with other weights
            vae = None if vae_chunk is chunk else chunk_arrays(vae_chunk)
            steps_replayed = None if replayed is None else step_arrays(replayed)
            metrics = self.hand_gradients.compute(
                chunk_arrays(chunk), record, noise, targets, vae, steps_replayed
            )
        else:
            self.optimizer.zero_grad()
            total, terms = self.loss(chunk, noise, targets, vae_chunk, replayed)
            total.backward()
            metrics = terms.numpy().astype(np.float64)
        if train_policy:
            self._warm_up(chunk.action.shape[0] * chunk.action.shape[1])
            self.optimizer.step()
            self.return_statistics, self.reward_scaler = kept[-1].statistics, kept[-1].scaler
        else:
            self.optimizer.step(skip=(0,))  # group 0 is the actor-critic
        self.model.weights_changed()
        return metrics

    def _warm_up(self, chunk_steps: int) -> None:
        """The actor-critic's learning rate for this step: rising linearly over ``a2c_warmup_steps``.

        Derived from the steps the actor-critic's Adam has taken, which checkpoints restore, so a
        resumed run continues the same schedule.
        """
        warmup = self.config.a2c_warmup_steps
        if warmup > 0:
            done = (self.optimizer.steps_taken(0) + 1) * chunk_steps
            self.optimizer.scale_learning_rate(0, min(1.0, done / warmup))


def chunk_arrays(chunk: Chunk) -> ChunkArrays:
    """The chunk's tensors as NumPy arrays sharing their memory."""
    return ChunkArrays(
        encoder_input=None if chunk.encoder_input is None else chunk.encoder_input.numpy(),
        observation=chunk.observation.numpy(),
        episode_start=chunk.episode_start.numpy(),
        action=chunk.action.numpy(),
        opponent_observation=chunk.opponent_observation.numpy(),
        opponent_action=chunk.opponent_action.numpy(),
        initial_state=None
        if chunk.initial_state is None
        else (chunk.initial_state.hidden.numpy(), chunk.initial_state.cell.numpy()),
    )


def step_arrays(steps: ReplayedSteps) -> StepArrays:
    """The replayed steps' tensors as NumPy arrays sharing their memory."""
    return StepArrays(*(part.numpy() for part in steps))


def concatenate_copies(chunks: list[Chunk]) -> Chunk:
    """Chunks of the same length side by side, as one chunk of all their copies (no acting record)."""

    def joined(name: str) -> Tensor:
        return torch.cat([getattr(chunk, name) for chunk in chunks], dim=1)

    first = chunks[0]
    state = first.initial_state
    return Chunk(
        encoder_input=None if first.encoder_input is None else joined('encoder_input'),
        observation=joined('observation'),
        episode_start=joined('episode_start'),
        action=joined('action'),
        reward=joined('reward'),
        done=joined('done'),
        truncation_value=joined('truncation_value'),
        truncated=joined('truncated'),
        opponent_observation=joined('opponent_observation'),
        opponent_action=joined('opponent_action'),
        initial_state=None
        if state is None
        else EncoderState(
            torch.cat([c.initial_state.hidden for c in chunks if c.initial_state is not None]),
            torch.cat([c.initial_state.cell for c in chunks if c.initial_state is not None]),
        ),
    )
