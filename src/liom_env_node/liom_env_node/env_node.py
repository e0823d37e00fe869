"""The env node: copies of an environment with an opponent set, stepped in lockstep with the agent.

Topics (relative, so the node's namespace is its arena, e.g. ``/arena_0``):

* publishes ``agent/observation`` (the controlled agent's local view, one tick for all copies,
  and the final observations of episodes that end);
* publishes ``opponent/observation``, ``opponent/action`` and ``opponent/episode`` (privileged:
  for the trainer and the recorder) unless ``publish_privileged`` is false, in which case those
  publishers are not even created;
* subscribes ``agent/action``;
* publishes ``markers`` (``visualization_msgs/MarkerArray``, :func:`~liom_msgs_py.topics.view_qos`)
  every 1 / ``markers_hz`` seconds when ``markers_hz`` > 0: the live view of copy ``markers_copy``
  (:mod:`liom_env_node.arena_markers`). Off by default: training never pays for it;
* publishes ``env/spec`` once (transient-local): the environment and its sizes, which the agent
  and the trainer check their model against. It reads the topic too: a second env node in the
  same arena (two lockstep loops on one set of topics drop each other's answers) stops with exit
  code 2 and a message naming the first, which keeps running and counts it (the second waits
  for the first to acknowledge its spec, at most ``flush_timeout_s``).

Each tick waits for every copy's answer as :class:`~liom_env_node.answer_wait.AnswerWait` decides:
without a limit for an agent's first answer, at most ``action_timeout_s`` once it has answered
(a fault path), and not at all once the agent has left the graph. A tick given up truncates every
copy's episode (:meth:`Lockstep.truncate`) and holds the next tick until the agent is heard from
again or another appears; without an agent on the graph the next tick is held until one appears.
A malformed or mismatched answer is dropped with a logged reason and counted. The node stops
after ``episodes`` finished episodes (0: never) and prints one ``LIOM_ENV`` JSON line: returns per
opponent, timeouts, lost agents, drops.
"""

from __future__ import annotations

import json
import time
import uuid
from collections import defaultdict
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.task import Future
from rclpy.topic_endpoint_info import TopicEndpointInfo
from visualization_msgs.msg import MarkerArray

from liom_env_node.answer_wait import AnswerWait, Endpoints
from liom_env_node.arena import Arena
from liom_env_node.arena_markers import arena_markers, require_view
from liom_env_node.environments import OPPONENT_SETS, load_environment
from liom_env_node.lockstep import Lockstep, Tick
from liom_env_node.pettingzoo_vector import make_vector_env
from liom_msgs.msg import (
    AgentAction,
    AgentObservation,
    OpponentAction,
    OpponentEpisode,
    OpponentObservation,
)
from liom_msgs.msg import ArenaSpec as ArenaSpecMessage
from liom_msgs_py import (
    AgentObservationBatch,
    MessageError,
    OpponentActionBatch,
    OpponentEpisodeBatch,
    OpponentObservationBatch,
    StepKeys,
    declare_number,
    decode_agent_action,
    encode_agent_observation,
    encode_opponent_action,
    encode_opponent_episode,
    encode_opponent_observation,
    run_node,
    topics,
    wait_for_acknowledgements,
)
from liom_msgs_py.arena_spec import ArenaSpec, decode_arena_spec, encode_arena_spec

__all__ = ['MAX_COPIES', 'EnvNode', 'main', 'parameter_file']

MAX_COPIES = 4096
"""Most copies in one arena: one tick is one message of all of them (4,096 x 28 floats is 0.5 MB)."""


def parameter_file(environment: str) -> Path:
    """The shipped parameter file of a built-in environment (``--params-file`` it)."""
    return Path(str(resources.files('liom_env_node') / 'config' / f'{environment}.yaml'))


class EnvNode(Node):
    """Hosts one arena: ``copies`` copies of ``environment`` against the selected opponents."""

    def __init__(self) -> None:
        """Declare and validate the parameters, build the arena and the endpoints."""
        super().__init__('env_node')
        # Which of two env nodes in one arena came first is decided by this time: taken as the node
        # joins the graph, not after the environment has loaded (which takes seconds on a busy
        # machine), so that a node seen in the graph first is also the one that keeps the arena.
        started_ns = self.get_clock().now().nanoseconds
        environment = self._string(
            'environment', 'speaker_listener', 'built-in name or package.module:attribute'
        )
        copies = self._integer('copies', 1, f'environment copies in this arena (1 to {MAX_COPIES})')
        seed = self._integer('seed', 0, 'seed of the environments and the opponent draws (>= 0)')
        opponent_ids = self._integers(
            'opponent_ids', [-1], 'opponent ids drawn uniformly per episode; [-1]: all'
        )
        opponent_set = self._string(
            'opponent_set', 'training', f'the opponents: {" or ".join(OPPONENT_SETS)} (kept from training)'
        )
        self._timeout_s = self._number(
            'action_timeout_s',
            5.0,
            'longest wait for the answers to a tick once the agent has answered one (> 0; a fault path)',
        )
        self._episodes = self._integer('episodes', 0, 'stop after this many finished episodes (0: never)')
        self._flush_s = self._number(
            'flush_timeout_s', 4.0, 'at the end, longest wait for the readers to acknowledge every message'
        )
        self._privileged = self._boolean(
            'publish_privileged', True, "publish the opponent's topics (off: the agent's topics only)"
        )
        self._privileged_readers = self._integer(
            'wait_for_privileged_readers',
            0,
            'hold the first tick until each opponent topic has this many readers',
        )
        self._readers = self._integer(
            'wait_for_readers',
            1,
            'hold the first tick until agent/observation has this many readers (agent, recorder, ...)',
        )
        markers_hz = self._number('markers_hz', 0.0, 'publish the arena view on markers this often (0: off)')
        self._markers_copy = self._integer('markers_copy', 0, 'the copy the arena view shows')
        _require(1 <= copies <= MAX_COPIES, 'copies', f'an integer in [1, {MAX_COPIES}]', copies)
        _require(seed >= 0, 'seed', 'an integer >= 0', seed)
        _require(self._timeout_s > 0, 'action_timeout_s', 'a number > 0', self._timeout_s)
        _require(self._episodes >= 0, 'episodes', 'an integer >= 0', self._episodes)
        _require(self._flush_s >= 0, 'flush_timeout_s', 'a number >= 0', self._flush_s)
        _require(self._readers >= 1, 'wait_for_readers', 'an integer >= 1', self._readers)
        _require(
            self._privileged_readers >= 0,
            'wait_for_privileged_readers',
            'an integer >= 0',
            self._privileged_readers,
        )
        _require(markers_hz >= 0, 'markers_hz', 'a number >= 0', markers_hz)
        _require(
            0 <= self._markers_copy < copies, 'markers_copy', f'a copy, 0 to {copies - 1}', self._markers_copy
        )
        _require(
            opponent_set in OPPONENT_SETS, 'opponent_set', f'one of {", ".join(OPPONENT_SETS)}', opponent_set
        )
        try:
            spec = load_environment(environment)
            if opponent_set != 'training' and spec.make_held_out_opponents is None:
                msg = f"parameter 'opponent_set': environment {spec.name!r} has no held-out opponent set"
                raise ValueError(msg)
            opponents = spec.opponents(opponent_set)
            ids = None if list(opponent_ids) == [-1] else [int(i) for i in opponent_ids]
            arena = Arena(make_vector_env(spec, copies, seed), opponents, ids, seed)
        except ValueError as error:
            if str(error).startswith('parameter '):
                raise
            msg = f'parameter {"opponent_ids" if "opponent" in str(error) else "environment"!r}: {error}'
            raise ValueError(msg) from error
        if markers_hz > 0:
            try:
                require_view(arena.env)
            except ValueError as error:
                msg = f"parameter 'markers_hz': {error}"
                raise ValueError(msg) from error
        self._spec = spec
        self._lockstep = Lockstep(arena, seed)
        self._arena_name = self.get_namespace()

        self._obs_pub = self.create_publisher(AgentObservation, topics.AGENT_OBSERVATION, topics.stream_qos())
        self._opp_pubs = None
        if self._privileged:
            self._opp_pubs = (
                self.create_publisher(OpponentObservation, topics.OPPONENT_OBSERVATION, topics.stream_qos()),
                self.create_publisher(OpponentAction, topics.OPPONENT_ACTION, topics.stream_qos()),
                self.create_publisher(OpponentEpisode, topics.OPPONENT_EPISODE, topics.stream_qos()),
            )
        self._action_sub = self.create_subscription(
            AgentAction, topics.AGENT_ACTION, self._on_action, topics.answer_qos(depth=10)
        )
        self.done: Future = Future()
        spaces = spec.spaces()
        self.arena_spec = ArenaSpec(
            arena=self._arena_name,
            env_id=uuid.uuid4().hex,
            started_ns=started_ns,
            environment=spec.name,
            copies=copies,
            observation_dim=spaces.controlled_observation_dim,
            action_sizes=tuple(spaces.controlled_action_sizes),
            opponent_observation_dim=spaces.opponent_observation_dim,
            opponent_action_sizes=tuple(spaces.opponent_action_sizes),
        )
        self._refused_envs: set[str] = set()
        self._refusal: ValueError | None = None
        self._refusal_deadline = 0.0
        self._spec_pub = self.create_publisher(ArenaSpecMessage, topics.ARENA_SPEC, topics.spec_qos())
        self._spec_pub.publish(encode_arena_spec(self.arena_spec))
        self.create_subscription(ArenaSpecMessage, topics.ARENA_SPEC, self._on_spec, topics.spec_qos())
        self._started = False
        self._wait = AnswerWait(self._timeout_s)
        self._endpoint_counts = (-1, -1)
        self._endpoint_ids: tuple[Endpoints, Endpoints] = (frozenset(), frozenset())
        self._waiting_reported = False
        self._sent_ns = 0
        self._ticks = 0
        self._first_tick: float | None = None
        self._last_tick = 0.0
        self._timeouts = 0
        self._agents_lost = 0
        self._dropped: dict[str, int] = defaultdict(int)
        self._returns: dict[int, list[float]] = defaultdict(list)
        self._episode_return = np.zeros(copies)
        self._opponent_of = np.zeros(copies, dtype=np.int64)
        self._finished = 0
        self._latencies_ms: list[float] = []
        self._published: dict[str, int] = defaultdict(int)
        self._pending_tick: Tick | None = self._lockstep.reset()
        self._timer = self.create_timer(0.005, self._poll)
        if markers_hz > 0:
            self._markers_pub = self.create_publisher(MarkerArray, topics.ARENA_MARKERS, topics.view_qos())
            self.create_timer(1.0 / markers_hz, self._publish_markers)
        self.get_logger().info(
            f'{spec.name}: {copies} copies, {"held-out " if opponent_set == "held_out" else ""}'
            f'opponents {arena.opponent_ids.tolist()}, '
            f'privileged topics {"on" if self._privileged else "off"}'
        )

    def _declare(self, name: str, default: object, description: str) -> object:
        # The default fixes the parameter's type: rclpy refuses a value of another type.
        return self.declare_parameter(name, default, ParameterDescriptor(description=description)).value

    def _string(self, name: str, default: str, description: str) -> str:
        return str(self._declare(name, default, description))

    def _integer(self, name: str, default: int, description: str) -> int:
        value = self._declare(name, default, description)
        assert isinstance(value, int)
        return value

    def _integers(self, name: str, default: list[int], description: str) -> list[int]:
        return [int(v) for v in self._declare(name, default, description)]  # type: ignore[attr-defined]

    def _number(self, name: str, default: float, description: str) -> float:
        return declare_number(self, name, default, description)

    def _boolean(self, name: str, default: bool, description: str) -> bool:
        return bool(self._declare(name, default, description))

    # --- lockstep ---------------------------------------------------------------------------

    def _agent_present(self) -> bool:
        agents = self._action_sub.get_publisher_count()
        matched = agents >= 1 and self._obs_pub.get_subscription_count() >= 1
        if matched and not self._started:
            # The first tick waits for the expected readers, so that a recorder or a trainer gets
            # the run from its first message (the agent never reads the privileged topics).
            matched = self._obs_pub.get_subscription_count() >= self._readers and (
                self._opp_pubs is None
                or all(p.get_subscription_count() >= self._privileged_readers for p in self._opp_pubs)
            )
        if not matched or not self._wait.may_send(*self._endpoints()):
            return False
        self._started = True
        return True

    def _endpoints(self) -> tuple[Endpoints, Endpoints]:
        """Ids of the ``agent/action`` publishers and ``agent/observation`` readers on the graph.

        Asked of the graph only when one of the two counts changed since the last time: the
        counts cost a fifth of the query, and this runs for every tick.
        """
        counts = (self._action_sub.get_publisher_count(), self._obs_pub.get_subscription_count())
        if counts != self._endpoint_counts:
            self._endpoint_counts = counts
            self._endpoint_ids = (
                _ids(self.get_publishers_info_by_topic(self._action_sub.topic_name)),
                _ids(self.get_subscriptions_info_by_topic(self._obs_pub.topic_name)),
            )
        return self._endpoint_ids

    def _poll(self) -> None:
        if self._pending_tick is not None:
            if self._agent_present():
                tick, self._pending_tick = self._pending_tick, None
                self._publish(tick)
            return
        now = time.monotonic()
        reason = self._wait.give_up(now, self._action_sub.get_publisher_count())
        if reason is None:
            first_answer = not self._wait.proven and not self._waiting_reported
            if first_answer and self._wait.waited(now) > self._timeout_s:
                self._waiting_reported = True
                self.get_logger().info(
                    f'no answer yet to the first tick for this agent after {self._timeout_s} s; '
                    'waiting (the timeout applies once it has answered a tick)'
                )
            return
        tick = self._lockstep.tick
        if reason == 'timeout':
            self._timeouts += 1
            why = f'within {self._timeout_s} s'
        else:
            self._agents_lost += 1
            why = 'before the agent left the graph'
        self.get_logger().warning(
            f'{self._lockstep.answered} of {self._lockstep.copies} copies answered step '
            f'{int(tick.step.max())} {why}; truncating their episodes and holding the next tick '
            'until the agent is heard from or another is matched'
        )
        self._advance(self._lockstep.truncate())

    def _on_spec(self, msg: ArenaSpecMessage) -> None:
        try:
            other = decode_arena_spec(msg)
        except MessageError as error:
            self._dropped['malformed spec'] += 1
            self.get_logger().warning(f'dropped ArenaSpec (malformed): {error}')
            return
        own = self.arena_spec
        if other.env_id == own.env_id or other.env_id in self._refused_envs:
            return
        if own.precedes(other):
            self._refused_envs.add(other.env_id)
            self.get_logger().warning(
                f'a second env node ({other.env_id}) started in {own.arena}; '
                'it stops, this one keeps the arena'
            )
            return
        if self._refusal is not None:
            return
        self._timer.cancel()
        self._refusal = ValueError(
            f'{own.arena} already has an env node (id {other.env_id}, {other.copies} copies of '
            f"{other.describe()}): two env nodes in one arena drop each other's answers; run this "
            'one in another namespace (for example -r __ns:=/arena_1)'
        )
        self._refusal_deadline = time.monotonic() + self._flush_s
        self._refusal_timer = self.create_timer(0.05, self._stop_refused)

    def _stop_refused(self) -> None:
        """Stop once the env node that keeps the arena has this one's spec, so it counts the refusal.

        This node may have the other's spec before the other has this one's, and a process that
        exits takes its unacknowledged messages with it. So it waits until a reader besides its
        own is matched (in an arena of env nodes alone, the other's) and every matched reader has
        acknowledged. ``flush_timeout_s`` bounds the wait, for another that has gone meanwhile.
        """
        remaining = self._refusal_deadline - time.monotonic()
        matched = self._spec_pub.get_subscription_count() >= 2
        if not matched and remaining > 0:
            return
        if matched:
            wait_for_acknowledgements([self._spec_pub], max(0.0, remaining))
        self._refusal_timer.cancel()
        if self._refusal is not None and not self.done.done():
            self.done.set_exception(self._refusal)

    def _on_action(self, msg: AgentAction) -> None:
        try:
            batch = decode_agent_action(msg)
        except MessageError as error:
            self._drop('malformed', str(error))
            return
        if batch.arena != self._arena_name:
            self._drop('other arena', f'{batch.arena!r} is not {self._arena_name!r}')
            return
        self._wait.heard()
        if self._pending_tick is not None:
            self._drop('stale', 'no tick is waiting for answers')
            return
        refused = self._lockstep.answer(
            batch.keys.copy.astype(np.int64),
            batch.keys.episode.astype(np.int64),
            batch.keys.step.astype(np.int64),
            batch.action.astype(np.int64),
        )
        for reason, count in refused.items():
            self._drop(reason, f'{count} of {len(batch.keys.copy)} rows', count)
        if self._lockstep.complete:
            self._wait.answered()
            self._waiting_reported = False
            self._latencies_ms.append((time.monotonic_ns() - self._sent_ns) / 1e6)
            self._advance(self._lockstep.step())

    def _advance(self, tick: Tick) -> None:
        self._ticks += 1
        self._last_tick = time.perf_counter()
        self._account(tick)
        if self._episodes and self._finished >= self._episodes:
            # The episodes' ends still go out (trainer and recorder want them), the next tick not.
            self._publish(tick, last=True)
            self._finish()
            return
        if self._agent_present():
            self._publish(tick)
        else:
            # The episodes' ends go out now (the trainer and the recorder wait for them); the next
            # tick is held until an agent is back.
            self._publish(tick, last=True)
            self._pending_tick = replace(tick, finals=None, acted=None)

    def _drop(self, kind: str, reason: str, count: int = 1) -> None:
        self._dropped[kind] += count
        self.get_logger().warning(f'dropped AgentAction ({kind}): {reason}')

    def _account(self, tick: Tick) -> None:
        if tick.finals is not None and tick.acted is None:  # a timeout: cut episodes are not returns
            self._episode_return[:] = 0.0
        elif tick.finals is not None:
            final = tick.finals
            self._episode_return[final.copy] += final.reward
            for copy in final.copy.tolist():
                self._returns[int(self._opponent_of[copy])].append(float(self._episode_return[copy]))
            self._finished += len(final.copy)
            self._episode_return[final.copy] = 0.0
        live = tick.step > 0
        self._episode_return[live] += tick.reward[live]
        if tick.started is not None:
            self._opponent_of[tick.started[0]] = tick.started[2]

    # --- publishing -------------------------------------------------------------------------

    def _send(self, publisher: Publisher, msg: Any) -> None:
        # Every data message names this env node (ArenaSpec.env_id): a reader tells a restarted
        # env by it (liom_msgs_py.publishers). None of them is spatial, so frame_id is free.
        msg.header.frame_id = self.arena_spec.env_id
        publisher.publish(msg)

    def _publish(self, tick: Tick, last: bool = False) -> None:
        stamp = self.get_clock().now().nanoseconds
        arena = self._arena_name
        if tick.finals is not None:
            final = tick.finals
            self._published[topics.AGENT_OBSERVATION] += 1
            self._send(
                self._obs_pub,
                encode_agent_observation(
                    AgentObservationBatch(
                        arena=arena,
                        keys=_keys(final.copy, final.episode, final.step),
                        observation=final.observation,
                        reward=final.reward,
                        terminated=final.terminated,
                        truncated=final.truncated,
                    ),
                    stamp,
                ),
            )
        copies = np.arange(self._lockstep.copies)
        keys = _keys(copies, tick.episode, tick.step)
        if self._opp_pubs is not None:
            observation_pub, action_pub, episode_pub = self._opp_pubs
            if tick.acted is not None:
                copy, episode, step, action = tick.acted
                self._published[topics.OPPONENT_ACTION] += 1
                self._send(
                    action_pub,
                    encode_opponent_action(
                        OpponentActionBatch(
                            arena=arena, keys=_keys(copy, episode, step), action=action.astype(np.int32)
                        ),
                        stamp,
                    ),
                )
            if tick.started is not None and not last:
                copy, episode, opponent = tick.started
                self._published[topics.OPPONENT_EPISODE] += 1
                self._send(
                    episode_pub,
                    encode_opponent_episode(
                        OpponentEpisodeBatch(
                            arena=arena,
                            copy=copy.astype(np.uint32),
                            episode=episode.astype(np.uint64),
                            opponent_set=self._spec.name,
                            opponent_id=opponent.astype(np.uint32),
                        ),
                        stamp,
                    ),
                )
            if last:
                return
            self._published[topics.OPPONENT_OBSERVATION] += 1
            self._send(
                observation_pub,
                encode_opponent_observation(
                    OpponentObservationBatch(arena=arena, keys=keys, observation=tick.opponent_observation),
                    stamp,
                ),
            )
        if last:
            return
        self._sent_ns = time.monotonic_ns()
        self._wait.sent(self._sent_ns / 1e9, *self._endpoints())
        if self._first_tick is None:
            self._first_tick = time.perf_counter()
        self._published[topics.AGENT_OBSERVATION] += 1
        self._send(
            self._obs_pub,
            encode_agent_observation(
                AgentObservationBatch(
                    arena=arena,
                    keys=keys,
                    observation=tick.observation,
                    reward=tick.reward,
                    terminated=np.zeros(len(copies), np.bool_),
                    truncated=np.zeros(len(copies), np.bool_),
                ),
                stamp,
            ),
        )

    def _publish_markers(self) -> None:
        # The opponent's id is privileged: shown only where the opponent's topics are published.
        view = arena_markers(
            self._lockstep.arena,
            self._markers_copy,
            self.get_clock().now().nanoseconds,
            show_opponent=self._privileged,
        )
        self._published[topics.ARENA_MARKERS] += 1
        self._markers_pub.publish(view)

    def summary(self) -> dict[str, object]:
        """What the node did: returns per opponent, ticks, timeouts, drops, round trips."""
        returns = [value for values in self._returns.values() for value in values]
        latencies = np.asarray(self._latencies_ms)
        elapsed = 0.0 if self._first_tick is None else self._last_tick - self._first_tick
        return {
            'arena': self._arena_name,
            'environment': self._spec.name,
            'episodes': len(returns),
            'return_mean': float(np.mean(returns)) if returns else None,
            'return_by_opponent': {str(k): float(np.mean(v)) for k, v in sorted(self._returns.items())},
            'ticks': self._ticks,
            'timeouts': self._timeouts,
            'agents_lost': self._agents_lost,
            'envs_refused': len(self._refused_envs),
            'dropped': dict(self._dropped),
            'published': dict(self._published),
            'steps_per_second': round(self._ticks * self._lockstep.copies / elapsed, 1)
            if elapsed > 0
            else None,
            # None before the first answered tick: a summary line is JSON, and NaN is not.
            'round_trip_ms_p50': round(float(np.percentile(latencies, 50)), 3) if latencies.size else None,
            'round_trip_ms_p99': round(float(np.percentile(latencies, 99)), 3) if latencies.size else None,
        }

    def flush(self) -> list[str]:
        """Wait (up to ``flush_timeout_s``) until every reader acknowledged every message.

        Returns the topics still unacknowledged at the deadline (see
        :func:`~liom_msgs_py.spinning.wait_for_acknowledgements`).
        """
        unacknowledged = wait_for_acknowledgements([self._obs_pub, *(self._opp_pubs or ())], self._flush_s)
        if unacknowledged:
            self.get_logger().warning(
                f'not acknowledged by every reader within {self._flush_s} s: {unacknowledged}'
            )
        return unacknowledged

    def _finish(self) -> None:
        self._timer.cancel()
        if not self.done.done():
            self.done.set_result(True)


def _keys(copy: np.ndarray, episode: np.ndarray, step: np.ndarray) -> StepKeys:
    return StepKeys(
        copy=copy.astype(np.uint32), episode=episode.astype(np.uint64), step=step.astype(np.uint32)
    )


def _ids(endpoints: list[TopicEndpointInfo]) -> Endpoints:
    return frozenset(bytes(endpoint.endpoint_gid).hex() for endpoint in endpoints)


def _require(ok: bool, name: str, expected: str, value: object) -> None:
    if not ok:
        msg = f'parameter {name!r} must be {expected}, got {value!r}'
        raise ValueError(msg)


def main(args: list[str] | None = None) -> int:
    """Run the env node; print one ``LIOM_ENV`` JSON line when it stops."""

    def report(node: EnvNode, stopped: bool) -> int:
        summary = {**node.summary(), 'unacknowledged': node.flush()}
        print('LIOM_ENV ' + json.dumps(summary, sort_keys=True), flush=True)
        return 0

    return run_node(
        'env_node',
        EnvNode,
        args,
        done=lambda node: node.done,
        exit_code=report,
        summary=lambda node: node.summary(),
    )


if __name__ == '__main__':
    raise SystemExit(main())
