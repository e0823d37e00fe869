"""The decoder playing the opponent (the paper's Table 1).

The decoder learns p_u(a-1 | o-1, z) to imitate the opponents. Table 1 lets it act in their
place: at every step the opponent's action is drawn from the decoder, given the opponent's own
observation and a sample z ~ q(z_t | tau_t) of the controlled agent's embedding at that step, and
the opponent's return is compared with the one its real policy gets.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.inference import ActingOutput, Array, NumpyActing
from liom_env_node.arena import Arena
from liom_env_node.opponents import OpponentSet
from liom_msgs_py.actions import sample_actions
from liom_trainer.decoder import OpponentDecoder
from liom_trainer.evaluation import Evaluation, evaluate_actor
from liom_trainer.methods import Method
from liom_trainer.rollout import ArenaActor

__all__ = ['DecoderOpponents', 'EmbeddingTap', 'evaluate_decoder_as_opponent']


class DecoderOpponents(OpponentSet):
    """An opponent set whose every member acts by sampling the decoder instead of its policy.

    The members' ids stay (so opponents are drawn and reported as before), their policies are
    not called. Before each step :attr:`posterior` must hold the controlled agent's q(z_t | tau_t)
    of that step, per copy: :class:`EmbeddingTap` puts it there.
    """

    def __init__(self, opponents: OpponentSet, decoder: OpponentDecoder) -> None:
        super().__init__(opponents.members)
        self.decoder = decoder
        self.posterior: tuple[Array, Array] | None = None
        """(mean, log variance) of z_t per copy, from this step's acting."""

    def act(
        self,
        ids: NDArray[np.int64],
        observation: NDArray[np.float32],
        state: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Draw z ~ q(z_t | tau_t), then a-1 ~ p_u(a-1 | o-1, z), for every copy.

        Raises:
            RuntimeError: No posterior was handed over for this step.
        """
        if self.posterior is None:
            msg = "the decoder plays the opponent from the agent's embedding: none was handed over"
            raise RuntimeError(msg)
        mean, log_variance = self.posterior
        self.posterior = None  # one embedding serves one step
        z = mean + np.exp(0.5 * log_variance) * rng.standard_normal(mean.shape).astype(np.float32)
        with torch.no_grad():
            logits = self.decoder.action(torch.from_numpy(observation), torch.from_numpy(z)).logits.numpy()
        noise = rng.gumbel(size=logits.shape).astype(np.float32)
        return sample_actions(logits, noise, self.decoder.opponent_action_sizes), state


class EmbeddingTap:
    """The actor's NumPy acting, handing each step's posterior to :class:`DecoderOpponents`."""

    def __init__(self, acting: NumpyActing, opponents: DecoderOpponents) -> None:
        self.acting = acting
        self.opponents = opponents

    def initial_state(self, batch: int) -> tuple[Array, Array] | None:
        """Zero encoder state, as the wrapped acting gives it."""
        return self.acting.initial_state(batch)

    def step(
        self,
        encoder_input: Array | None,
        observation: Array,
        state: tuple[Array, Array] | None,
        trace: bool = False,
    ) -> ActingOutput:
        """Act as the wrapped acting does, and keep the posterior of z_t for the opponents' turn."""
        out = self.acting.step(encoder_input, observation, state, trace)
        if out.mean is None or out.log_variance is None:
            msg = 'the decoder plays the opponent from an embedding: this model has no encoder'
            raise ValueError(msg)
        self.opponents.posterior = (out.mean, out.log_variance)
        return out


def evaluate_decoder_as_opponent(
    arena: Arena,
    model: AgentModel,
    decoder: OpponentDecoder,
    method: Method,
    seed: int,
    keep_embeddings: bool = False,
) -> Evaluation:
    """One episode per copy of ``arena`` with the decoder acting for every opponent.

    The arena's opponents are replaced for the evaluation and put back after it. Everything else
    is :func:`~liom_trainer.evaluation.evaluate`'s protocol, so the same ``seed`` plays the same
    initial states and opponent draws as an evaluation against the real policies.
    ``keep_embeddings`` keeps every state's posterior and the actions the decoder took.

    Raises:
        ValueError: ``model`` has no encoder (NOM): there is no embedding to decode from.
    """
    if model.encoder is None:
        msg = f'the decoder plays the opponent from an embedding: a {method.name!r} model has no encoder'
        raise ValueError(msg)
    real = arena.opponents
    replaced = DecoderOpponents(real, decoder)
    arena.opponents = replaced
    try:
        actor = ArenaActor(arena, model, method)
        actor.acting = EmbeddingTap(actor.acting, replaced)  # type: ignore[assignment]
        return evaluate_actor(actor, seed, keep_embeddings)
    finally:
        arena.opponents = real
