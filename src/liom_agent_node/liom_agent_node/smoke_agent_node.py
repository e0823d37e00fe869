"""Agent side of the end-to-end smoke: answers lockstep ticks from local topics only.

It subscribes to exactly ``agent/observation`` and ``/liom/model``, applies a model update after
the codec has checked its sizes and checksum, and answers each tick with an AgentAction and an
AgentEmbedding computed by a linear stand-in for the encoder and policy:
``action = argmax(policy @ o)``, ``mean = encoder @ o``, ``log_var = 0``. The smoke trainer
recomputes both to prove the update arrived intact and was used.
"""

from __future__ import annotations

import json

import numpy as np
from numpy.typing import NDArray
from rclpy.node import Node
from rclpy.publisher import Publisher

from liom_msgs.msg import AgentAction, AgentEmbedding, AgentObservation, ModelUpdate
from liom_msgs_py import (
    AgentActionBatch,
    AgentEmbeddingBatch,
    MessageError,
    ModelWeights,
    StepKeys,
    decode_agent_observation,
    decode_model_update,
    encode_agent_action,
    encode_agent_embedding,
    run_node,
    topics,
)

__all__ = ['SmokeAgentNode', 'initial_model', 'linear_stand_in', 'main']


def initial_model(n_actions: int, latent_dim: int, observation_dim: int) -> ModelWeights:
    """Return model version 0, the untrained model every smoke agent starts with: all-zero weights."""
    return ModelWeights(
        version=0,
        environment='smoke',
        method='linear',
        config={},
        tensors={
            'policy': np.zeros((n_actions, observation_dim), np.float32),
            'encoder': np.zeros((latent_dim, observation_dim), np.float32),
        },
    )


def linear_stand_in(
    weights: ModelWeights, observation: NDArray[np.float32]
) -> tuple[NDArray[np.int32], NDArray[np.float32]]:
    """Return (actions, embedding means) of the smoke's linear model for observation rows."""
    action = np.argmax(observation @ weights.tensors['policy'].T, axis=1).astype(np.int32)
    mean = (observation @ weights.tensors['encoder'].T).astype(np.float32)
    return action[:, None], mean


class SmokeAgentNode(Node):
    """Answers every AgentObservation tick with an action and an embedding."""

    def __init__(self) -> None:
        """Declare parameters and create the two subscriptions and two publications."""
        super().__init__('smoke_agent_node')
        n_actions = int(self.declare_parameter('n_actions', 5).value)
        latent_dim = int(self.declare_parameter('latent_dim', 3).value)
        obs_dim = int(self.declare_parameter('observation_dim', 13).value)
        for name, value in (
            ('n_actions', n_actions),
            ('latent_dim', latent_dim),
            ('observation_dim', obs_dim),
        ):
            if value < 1:
                raise ValueError(f'parameter {name!r} must be >= 1, got {value}')
        self._model = initial_model(n_actions, latent_dim, obs_dim)
        self._answered = 0
        self._dropped: dict[str, int] = {}
        self._rejected_models: list[str] = []
        # The action and embedding publishers appear only once this node hears the env (its
        # reader has matched a publisher). The env waits for an action publisher before its first
        # tick, so that wait then also guarantees the tick reaches this node.
        self._action_pub: Publisher | None = None
        self._embedding_pub: Publisher | None = None
        self._obs_sub = self.create_subscription(
            AgentObservation, topics.AGENT_OBSERVATION, self._on_observation, topics.stream_qos()
        )
        self.create_subscription(ModelUpdate, topics.MODEL, self._on_model, topics.model_qos())
        self._announce_timer = self.create_timer(0.005, self._announce_when_matched)

    def _announce_when_matched(self) -> None:
        if self._obs_sub.get_publisher_count() < 1:
            return
        self._announce_timer.cancel()
        self._action_pub = self.create_publisher(AgentAction, topics.AGENT_ACTION, topics.answer_qos())
        self._embedding_pub = self.create_publisher(
            AgentEmbedding, topics.AGENT_EMBEDDING, topics.answer_qos()
        )

    def _on_model(self, msg: ModelUpdate) -> None:
        try:
            weights = decode_model_update(msg)
        except MessageError as exc:
            self._reject_model(str(exc))
            return
        if weights.shapes() != self._model.shapes():
            self._reject_model(
                f"tensor shapes {weights.shapes()} differ from the model's {self._model.shapes()}"
            )
            return
        if weights.version <= self._model.version:
            self._reject_model(f'version {weights.version} is not newer than {self._model.version}')
            return
        self._model = weights
        self.get_logger().info(f'applied model version {weights.version}')

    def _reject_model(self, reason: str) -> None:
        self._rejected_models.append(reason)
        self.get_logger().warning(f'rejected model update, keeping version {self._model.version}: {reason}')

    def _on_observation(self, msg: AgentObservation) -> None:
        try:
            batch = decode_agent_observation(msg)
        except MessageError as exc:
            self._drop('malformed', str(exc))
            return
        if batch.observation.shape[1] != self._model.tensors['policy'].shape[1]:
            self._drop('wrong observation size', f'{batch.observation.shape[1]} values per row')
            return
        live = ~(batch.terminated | batch.truncated)
        if not live.any() or self._action_pub is None or self._embedding_pub is None:
            return
        keys = StepKeys(
            copy=batch.keys.copy[live], episode=batch.keys.episode[live], step=batch.keys.step[live]
        )
        action, mean = linear_stand_in(self._model, batch.observation[live])
        stamp = self.get_clock().now().nanoseconds
        version = self._model.version
        self._action_pub.publish(
            encode_agent_action(
                AgentActionBatch(arena=batch.arena, keys=keys, action=action, model_version=version), stamp
            )
        )
        self._embedding_pub.publish(
            encode_agent_embedding(
                AgentEmbeddingBatch(
                    arena=batch.arena,
                    keys=keys,
                    mean=mean,
                    log_var=np.zeros_like(mean),
                    model_version=version,
                ),
                stamp,
            )
        )
        self._answered += 1

    def _drop(self, kind: str, reason: str) -> None:
        self._dropped[kind] = self._dropped.get(kind, 0) + 1
        self.get_logger().warning(f'dropped AgentObservation ({kind}): {reason}')

    def summary(self) -> dict[str, object]:
        """Return what the node did, for the SMOKE_AGENT line."""
        return {
            'ticks_answered': self._answered,
            'model_version': self._model.version,
            'dropped': self._dropped,
            'rejected_models': self._rejected_models,
        }


def main(args: list[str] | None = None) -> int:
    """Spin until SIGINT or SIGTERM, then print one ``SMOKE_AGENT`` JSON line."""

    def report(node: SmokeAgentNode, stopped: bool) -> int:
        print('SMOKE_AGENT ' + json.dumps(node.summary(), sort_keys=True), flush=True)
        return 0

    return run_node('smoke_agent_node', SmokeAgentNode, args, exit_code=report)


if __name__ == '__main__':
    raise SystemExit(main())
