"""Environment side of the end-to-end smoke: synthetic episodes exchanged in lockstep over DDS.

It publishes every environment-side message type (the agent's observation, and the opponent's
observation, action and episode identity) for ``copies`` copies, waits for the matching
AgentAction of each tick with a bounded wait, and prints one ``SMOKE_ENV`` JSON line with what it
measured. It is the stand-in for the real env node until the environments land.
"""

from __future__ import annotations

import json
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.task import Future

from liom_msgs.msg import AgentAction, AgentObservation, OpponentAction, OpponentEpisode, OpponentObservation
from liom_msgs_py import (
    AgentObservationBatch,
    MessageError,
    OpponentActionBatch,
    OpponentEpisodeBatch,
    OpponentObservationBatch,
    StepKeys,
    decode_agent_action,
    encode_agent_observation,
    encode_opponent_action,
    encode_opponent_episode,
    encode_opponent_observation,
    run_node,
    topics,
)

__all__ = ['SmokeEnvNode', 'main']


class SmokeEnvNode(Node):
    """Publishes synthetic lockstep ticks and counts the agent's answers."""

    def __init__(self) -> None:
        """Declare and validate parameters, create the endpoints and the polling timer."""
        super().__init__('smoke_env_node')
        self._copies = self._int_parameter('copies', 2, 'environment copies in this arena', 1)
        self._ticks = self._int_parameter('ticks', 100, 'lockstep ticks to answer before exiting', 1)
        self._episode_length = self._int_parameter('episode_length', 25, 'steps per episode', 1)
        self._obs_dim = self._int_parameter('observation_dim', 13, "agent's observation size", 1)
        self._opp_obs_dim = self._int_parameter(
            'opponent_observation_dim', 3, "opponent's observation size", 1
        )
        self._timeout_s = float(self.declare_parameter('action_timeout_s', 2.0).value)
        self._start_timeout_s = float(self.declare_parameter('start_timeout_s', 30.0).value)
        self._wait_for_trainer = bool(self.declare_parameter('wait_for_trainer', False).value)
        seed = self._int_parameter('seed', 0, 'random seed', 0)
        for name in ('action_timeout_s', 'start_timeout_s'):
            if not float(self.get_parameter(name).value) > 0:
                raise ValueError(f'parameter {name!r} must be > 0, got {self.get_parameter(name).value}')

        self._rng = np.random.default_rng(seed)
        self._arena = self.get_namespace()
        self._obs_pub = self.create_publisher(AgentObservation, topics.AGENT_OBSERVATION, topics.stream_qos())
        self._opp_obs_pub = self.create_publisher(
            OpponentObservation, topics.OPPONENT_OBSERVATION, topics.stream_qos()
        )
        self._opp_act_pub = self.create_publisher(OpponentAction, topics.OPPONENT_ACTION, topics.stream_qos())
        self._opp_ep_pub = self.create_publisher(
            OpponentEpisode, topics.OPPONENT_EPISODE, topics.stream_qos()
        )
        self._action_sub = self.create_subscription(
            AgentAction, topics.AGENT_ACTION, self._on_action, topics.answer_qos(depth=10)
        )

        self.done: Future = Future()
        self._created = time.monotonic()
        self._started = False
        self._episode = np.zeros(self._copies, dtype=np.uint64)
        self._step = 0
        self._pending: StepKeys | None = None
        self._sent_ns = 0
        self._latencies_ms: list[float] = []
        self._answered = 0
        self._timeouts = 0
        self._dropped: dict[str, int] = {}
        self._published = dict.fromkeys((*topics.PRIVILEGED_TOPICS, topics.AGENT_OBSERVATION), 0)
        self._timer = self.create_timer(0.01, self._poll)

    def _int_parameter(self, name: str, default: int, description: str, minimum: int) -> int:
        value = self.declare_parameter(name, default, ParameterDescriptor(description=description)).value
        if not isinstance(value, int) or value < minimum:
            raise ValueError(f'parameter {name!r} must be an integer >= {minimum}, got {value!r}')
        return value

    def _peers_ready(self) -> bool:
        if self._action_sub.get_publisher_count() < 1 or self._obs_pub.get_subscription_count() < 1:
            return False
        if not self._wait_for_trainer:
            return True
        # A trainer creates its model publisher only once all its subscriptions have matched.
        return (
            self.count_publishers(topics.MODEL) >= 1
            and self._obs_pub.get_subscription_count() >= 2
            and all(
                p.get_subscription_count() >= 1
                for p in (self._opp_obs_pub, self._opp_act_pub, self._opp_ep_pub)
            )
        )

    def _poll(self) -> None:
        now = time.monotonic()
        if not self._started:
            if self._peers_ready():
                self._started = True
                self.get_logger().info(f'peers matched after {now - self._created:.2f} s; starting')
                self._publish_tick(episode_start=True)
            elif now - self._created > self._start_timeout_s:
                self.get_logger().error(f'no agent matched within {self._start_timeout_s} s')
                self._finish()
            return
        if self._pending is not None and (time.monotonic_ns() - self._sent_ns) > self._timeout_s * 1e9:
            self._timeouts += 1
            self.get_logger().warning(
                f'no action for step {self._step} within {self._timeout_s} s; truncating the episode'
            )
            self._end_episode(truncated=True)

    def _on_action(self, msg: AgentAction) -> None:
        try:
            batch = decode_agent_action(msg)
        except MessageError as exc:
            self._drop(f'malformed: {exc}')
            return
        pending = self._pending
        if pending is None or batch.arena != self._arena or not _same_keys(batch.keys, pending):
            self._drop('does not answer the pending tick (stale, future or unknown copy)')
            return
        self._latencies_ms.append((time.monotonic_ns() - self._sent_ns) / 1e6)
        self._answered += 1
        self._pending = None
        if self._answered >= self._ticks:
            self._finish()
            return
        self._step += 1
        if self._step >= self._episode_length:
            self._end_episode(truncated=True)
        else:
            self._publish_tick(episode_start=False)

    def _drop(self, reason: str) -> None:
        kind = reason.split(':')[0]
        self._dropped[kind] = self._dropped.get(kind, 0) + 1
        self.get_logger().warning(f'dropped AgentAction: {reason}')

    def _keys(self) -> StepKeys:
        copies = np.arange(self._copies, dtype=np.uint32)
        return StepKeys(copy=copies, episode=self._episode, step=np.full(self._copies, self._step))

    def _end_episode(self, *, truncated: bool) -> None:
        # The final observation carries the done flag and expects no action.
        self._pending = None
        self._publish_observation(self._keys(), terminated=False, truncated=truncated)
        self._episode = self._episode + np.uint64(1)
        self._step = 0
        self._publish_tick(episode_start=True)

    def _publish_observation(self, keys: StepKeys, *, terminated: bool, truncated: bool) -> None:
        n = self._copies
        batch = AgentObservationBatch(
            arena=self._arena,
            keys=keys,
            observation=self._rng.normal(size=(n, self._obs_dim)).astype(np.float32),
            reward=np.zeros(n, np.float32) if keys.step[0] == 0 else -self._rng.random(n, np.float32),
            terminated=np.full(n, terminated),
            truncated=np.full(n, truncated),
        )
        self._obs_pub.publish(encode_agent_observation(batch, self.get_clock().now().nanoseconds))
        self._published[topics.AGENT_OBSERVATION] += 1

    def _publish_tick(self, *, episode_start: bool) -> None:
        keys = self._keys()
        stamp = self.get_clock().now().nanoseconds
        if episode_start:
            episodes = OpponentEpisodeBatch(
                arena=self._arena,
                copy=keys.copy,
                episode=keys.episode,
                opponent_set='smoke',
                opponent_id=self._rng.integers(0, 10, self._copies, dtype=np.uint32),
            )
            self._opp_ep_pub.publish(encode_opponent_episode(episodes, stamp))
            self._published[topics.OPPONENT_EPISODE] += 1
        opp_obs = OpponentObservationBatch(
            arena=self._arena,
            keys=keys,
            observation=self._rng.normal(size=(self._copies, self._opp_obs_dim)).astype(np.float32),
        )
        opp_act = OpponentActionBatch(
            arena=self._arena, keys=keys, action=self._rng.integers(0, 5, (self._copies, 1), dtype=np.int32)
        )
        self._opp_obs_pub.publish(encode_opponent_observation(opp_obs, stamp))
        self._opp_act_pub.publish(encode_opponent_action(opp_act, stamp))
        self._published[topics.OPPONENT_OBSERVATION] += 1
        self._published[topics.OPPONENT_ACTION] += 1
        self._pending = keys
        self._sent_ns = time.monotonic_ns()
        self._publish_observation(keys, terminated=False, truncated=False)

    def _finish(self) -> None:
        self._timer.cancel()
        latencies = np.asarray(self._latencies_ms or [np.nan])
        summary = {
            'arena': self._arena,
            'copies': self._copies,
            'ticks_answered': self._answered,
            'timeouts': self._timeouts,
            'dropped': self._dropped,
            'published': self._published,
            'round_trip_ms_p50': round(float(np.percentile(latencies, 50)), 3),
            'round_trip_ms_p99': round(float(np.percentile(latencies, 99)), 3),
        }
        print('SMOKE_ENV ' + json.dumps(summary, sort_keys=True), flush=True)
        if not self.done.done():
            self.done.set_result(self._answered >= self._ticks and self._timeouts == 0)


def _same_keys(a: StepKeys, b: StepKeys) -> bool:
    return bool(
        np.array_equal(a.copy, b.copy)
        and np.array_equal(a.episode, b.episode)
        and np.array_equal(a.step, b.step)
    )


def main(args: list[str] | None = None) -> int:
    """Run the node until it has answered ``ticks`` ticks; exit 0 only if none timed out."""
    return run_node(
        'smoke_env_node',
        SmokeEnvNode,
        args,
        done=lambda node: node.done,
        exit_code=lambda node, stopped: 0 if stopped or node.done.result() else 1,
    )


if __name__ == '__main__':
    raise SystemExit(main())
