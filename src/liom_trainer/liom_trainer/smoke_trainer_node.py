"""Trainer side of the end-to-end smoke: publishes a model, aligns every stream, checks the agent.

It publishes one ModelUpdate (version 1, seeded random weights) on the transient-local model topic,
subscribes to the arena's local and privileged topics, joins the messages on (copy, episode, step)
and, for each joined entry, recomputes the agent's action and embedding with the model version the
agent reported. It prints one ``SMOKE_TRAINER`` JSON line and exits once ``expected_entries``
entries are joined (or ``timeout_s`` passes).
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.task import Future

from liom_agent_node.smoke_agent_node import initial_model, linear_stand_in
from liom_msgs.msg import (
    AgentAction,
    AgentEmbedding,
    AgentObservation,
    ModelUpdate,
    OpponentAction,
    OpponentEpisode,
    OpponentObservation,
)
from liom_msgs_py import (
    MessageError,
    ModelWeights,
    decode_agent_action,
    decode_agent_embedding,
    decode_agent_observation,
    decode_opponent_action,
    decode_opponent_episode,
    decode_opponent_observation,
    encode_model_update,
    run_node,
    topics,
)

__all__ = ['SmokeTrainerNode', 'main']

Key = tuple[int, int, int]
_PARTS = ('observation', 'action', 'embedding', 'opponent_observation', 'opponent_action')


class SmokeTrainerNode(Node):
    """Joins the six stream topics of one arena and verifies the agent's answers."""

    def __init__(self) -> None:
        """Declare parameters, publish the model and subscribe to every stream topic."""
        super().__init__('smoke_trainer_node')
        self._expected = int(self.declare_parameter('expected_entries', 200).value)
        self._timeout_s = float(self.declare_parameter('timeout_s', 60.0).value)
        n_actions = int(self.declare_parameter('n_actions', 5).value)
        latent_dim = int(self.declare_parameter('latent_dim', 3).value)
        obs_dim = int(self.declare_parameter('observation_dim', 13).value)
        seed = int(self.declare_parameter('seed', 1).value)
        if self._expected < 1 or not self._timeout_s > 0:
            raise ValueError('parameters expected_entries must be >= 1 and timeout_s > 0')
        rng = np.random.default_rng(seed)
        self._models = {
            0: initial_model(n_actions, latent_dim, obs_dim),
            1: ModelWeights(
                1,
                'smoke',
                'linear',
                {'obs_dim': obs_dim},
                {
                    'policy': rng.normal(size=(n_actions, obs_dim)).astype(np.float32),
                    'encoder': rng.normal(size=(latent_dim, obs_dim)).astype(np.float32),
                },
            ),
        }
        # The model publisher, which env nodes started with wait_for_trainer look for, appears only
        # once every subscription below has matched a publisher, so no tick is missed at start-up.
        self._model_pub: Publisher | None = None

        self._entries: dict[Key, dict[str, Any]] = {}
        self._received = dict.fromkeys((*topics.LOCAL_TOPICS, *topics.PRIVILEGED_TOPICS), 0)
        self._episodes: dict[tuple[int, int], int] = {}
        self._joined = 0
        self._mismatches: list[str] = []
        self._by_version: dict[int, int] = {}
        self._dropped = 0
        self._joined_episodes: set[tuple[int, int]] = set()
        qos = topics.stream_qos()
        self._streams = [
            self.create_subscription(AgentObservation, topics.AGENT_OBSERVATION, self._on_observation, qos),
            self.create_subscription(AgentAction, topics.AGENT_ACTION, self._on_action, topics.answer_qos()),
            self.create_subscription(
                AgentEmbedding, topics.AGENT_EMBEDDING, self._on_embedding, topics.answer_qos()
            ),
            self.create_subscription(OpponentObservation, topics.OPPONENT_OBSERVATION, self._on_opp_obs, qos),
            self.create_subscription(OpponentAction, topics.OPPONENT_ACTION, self._on_opp_act, qos),
            self.create_subscription(OpponentEpisode, topics.OPPONENT_EPISODE, self._on_episode, qos),
        ]
        self.done: Future = Future()
        self._deadline = time.monotonic() + self._timeout_s
        self._announce_timer = self.create_timer(0.005, self._announce_when_matched)
        self.create_timer(0.1, self._check_deadline)

    def _announce_when_matched(self) -> None:
        if not all(s.get_publisher_count() >= 1 for s in self._streams):
            return
        self._announce_timer.cancel()
        self._model_pub = self.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
        self._model_pub.publish(encode_model_update(self._models[1], self.get_clock().now().nanoseconds))

    def _check_deadline(self) -> None:
        if time.monotonic() > self._deadline:
            self.get_logger().error(
                f'only {self._joined} of {self._expected} entries joined in {self._timeout_s} s'
            )
            self._finish()

    def _store(self, topic: str, decode: Any, msg: Any, part: str, rows: Any) -> None:
        try:
            batch = decode(msg)
        except MessageError as exc:
            self._dropped += 1
            self.get_logger().warning(f'dropped {topic}: {exc}')
            return
        self._received[topic] += 1
        for i, key in enumerate(
            zip(batch.keys.copy.tolist(), batch.keys.episode.tolist(), batch.keys.step.tolist(), strict=True)
        ):
            entry = self._entries.setdefault(key, {})
            entry[part] = rows(batch, i)
            if all(p in entry for p in _PARTS):
                self._verify(key, self._entries.pop(key))

    def _on_observation(self, msg: AgentObservation) -> None:
        if any(msg.terminated) or any(msg.truncated):
            # Final observations of an episode expect no answer; keep them out of the join.
            self._received[topics.AGENT_OBSERVATION] += 1
            return
        self._store(
            topics.AGENT_OBSERVATION,
            decode_agent_observation,
            msg,
            'observation',
            lambda b, i: b.observation[i],
        )

    def _on_action(self, msg: AgentAction) -> None:
        self._store(
            topics.AGENT_ACTION,
            decode_agent_action,
            msg,
            'action',
            lambda b, i: (b.action[i], b.model_version),
        )

    def _on_embedding(self, msg: AgentEmbedding) -> None:
        self._store(
            topics.AGENT_EMBEDDING,
            decode_agent_embedding,
            msg,
            'embedding',
            lambda b, i: (b.mean[i], b.log_var[i], b.model_version),
        )

    def _on_opp_obs(self, msg: OpponentObservation) -> None:
        self._store(
            topics.OPPONENT_OBSERVATION,
            decode_opponent_observation,
            msg,
            'opponent_observation',
            lambda b, i: b.observation[i],
        )

    def _on_opp_act(self, msg: OpponentAction) -> None:
        self._store(
            topics.OPPONENT_ACTION, decode_opponent_action, msg, 'opponent_action', lambda b, i: b.action[i]
        )

    def _on_episode(self, msg: OpponentEpisode) -> None:
        try:
            batch = decode_opponent_episode(msg)
        except MessageError as exc:
            self._dropped += 1
            self.get_logger().warning(f'dropped {topics.OPPONENT_EPISODE}: {exc}')
            return
        self._received[topics.OPPONENT_EPISODE] += 1
        for copy, episode, opponent in zip(
            batch.copy.tolist(), batch.episode.tolist(), batch.opponent_id.tolist(), strict=True
        ):
            self._episodes[(copy, episode)] = opponent

    def _verify(self, key: Key, entry: dict[str, Any]) -> None:
        action, version = entry['action']
        mean, log_var, embedding_version = entry['embedding']
        model = self._models.get(version)
        if model is None or version != embedding_version:
            self._mismatches.append(f'{key}: unknown model version {version}/{embedding_version}')
        else:
            expected_action, expected_mean = linear_stand_in(model, entry['observation'][None, :])
            if not np.array_equal(action, expected_action[0]):
                self._mismatches.append(f'{key}: action {action.tolist()} != {expected_action[0].tolist()}')
            elif not np.allclose(mean, expected_mean[0], rtol=1e-5, atol=1e-5) or np.any(log_var != 0):
                self._mismatches.append(f"{key}: embedding differs from the model's")
        self._joined_episodes.add((key[0], key[1]))
        self._by_version[version] = self._by_version.get(version, 0) + 1
        self._joined += 1
        if self._joined >= self._expected:
            self._finish()

    def _finish(self) -> None:
        if self.done.done():
            return
        # Topics are not ordered relative to each other, so episode identities are checked last.
        for copy, episode in sorted(self._joined_episodes - set(self._episodes)):
            self._mismatches.append(f'copy {copy} episode {episode}: no OpponentEpisode received')
        summary = {
            'entries_joined': self._joined,
            'entries_by_model_version': {str(k): v for k, v in sorted(self._by_version.items())},
            'mismatches': len(self._mismatches),
            'first_mismatches': self._mismatches[:3],
            'received': self._received,
            'dropped': self._dropped,
        }
        print('SMOKE_TRAINER ' + json.dumps(summary, sort_keys=True), flush=True)
        self.done.set_result(self._joined >= self._expected and not self._mismatches)


def main(args: list[str] | None = None) -> int:
    """Run until the expected entries are joined; exit 0 only if all verified."""
    return run_node(
        'smoke_trainer_node',
        SmokeTrainerNode,
        args,
        done=lambda node: node.done,
        exit_code=lambda node, stopped: 0 if stopped or node.done.result() else 1,
    )


if __name__ == '__main__':
    raise SystemExit(main())
