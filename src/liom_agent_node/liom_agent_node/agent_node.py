"""The agent node: the trained agent deployed on its own local topics.

Subscribes to exactly ``agent/observation`` (relative: the arena's), ``env/spec`` (what the
arena runs: no opponent information) and ``/liom/model``; publishes ``agent/action`` and, with an
opponent model, ``agent/embedding``. It loads an execution
checkpoint (``liom train`` writes ``agent.npz``), runs the encoder and the policy for every live
row of each tick (:class:`~liom_agent_node.local_agent.LocalAgent`), and replaces its model with
an update from the transient-local model topic once the update's checksum (codec), version,
kind and shapes have been checked; a bad update is rejected with the reason logged and the
current model kept. A malformed observation is dropped with the reason logged and counted.

While training (``ticks_ahead`` > 0), it answers at most that many ticks beyond those the trainer
has reported learning from (``ModelUpdate.trained_arenas``), then holds the next tick until an
update reports more (:class:`~liom_agent_node.local_agent.TrainingPace`). The hold is decided by
events, not by the clock: a trainer that leaves the graph (no publisher on ``/liom/model``) leaves
the hold in place, since nothing would learn from the answers; a trainer that then appears (a
restarted one, resuming from its checkpoint, republishes the weights the agent has) starts the
count afresh and releases it (counted as ``released_by_new_trainer``). A trainer killed with
SIGKILL can look present until its DDS lease runs out, after its replacement has started; so a new
trainer is also told by the process id every update carries in ``header.frame_id``. Answers to
ticks published before this agent or the current trainer started (the observation topic's history,
sent to a restarted agent) do not count against the pace: no trainer learns from them
(``unlearnable_answers``). Only an opt-in
``model_wait_s`` > 0 bounds a hold in time (counted as ``unpaced_ticks``). With ``ticks_ahead``
= T (the trainer's rollout length) and a model published after every update the trainer learns
from exactly the policy it updates, as A2C requires; 2T lets the arena collect the next chunk
meanwhile (policy lag 1). Updates learned from other arenas are applied too, without releasing a hold.

A checkpoint that does not fit the arena (its ``env/spec`` names another environment or other
sizes), or a trainer that publishes models of another environment or method, is a
misconfiguration: the node stops with exit code 2 and a message naming both sides, instead of
dropping every tick or rejecting every update while the run goes on.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict, deque
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.task import Future

from liom_agent_node.agent_model import load_execution_checkpoint
from liom_agent_node.local_agent import LocalAgent, TrainingPace, apply_update, check_update
from liom_msgs.msg import AgentAction, AgentEmbedding, AgentObservation, ArenaSpec, ModelUpdate
from liom_msgs_py import (
    AgentActionBatch,
    AgentEmbeddingBatch,
    AgentObservationBatch,
    MessageError,
    StepKeys,
    declare_number,
    decode_agent_observation,
    decode_model_update,
    encode_agent_action,
    encode_agent_embedding,
    run_node,
    topics,
    wait_for_acknowledgements,
)
from liom_msgs_py.archive import ArchiveError
from liom_msgs_py.arena_spec import decode_arena_spec
from liom_msgs_py.publishers import Incarnations

__all__ = ['REJECTIONS_KEPT', 'AgentNode', 'main']

REJECTIONS_KEPT = 20
"""Rejected model updates whose reasons the summary lists (the latest; all are counted)."""


class AgentNode(Node):
    """Answers each tick of its arena with actions (and embeddings) from local information only."""

    def __init__(self) -> None:
        """Declare the parameters, load the checkpoint, create the endpoints."""
        super().__init__('agent_node')
        checkpoint = str(
            self.declare_parameter(
                'checkpoint', '', ParameterDescriptor(description='execution checkpoint (agent.npz) to load')
            ).value
        )
        seed = self.declare_parameter(
            'seed', 0, ParameterDescriptor(description='seed of the action sampling')
        ).value
        if not checkpoint:
            msg = "parameter 'checkpoint' must name an execution checkpoint file (agent.npz)"
            raise ValueError(msg)
        if not isinstance(seed, int) or seed < 0:
            msg = f"parameter 'seed' must be an integer >= 0, got {seed!r}"
            raise ValueError(msg)
        ticks_ahead = self.declare_parameter(
            'ticks_ahead',
            0,
            ParameterDescriptor(
                description='training: answer at most this many ticks beyond those the trainer has '
                'learned from (0: no pacing)'
            ),
        ).value
        self._model_wait_s = declare_number(
            self,
            'model_wait_s',
            0.0,
            'training: longest hold of a tick for a newer model (0: no limit)',
        )
        self._readers = self.declare_parameter(
            'wait_for_readers',
            1,
            ParameterDescriptor(
                description='hold the first answer until agent/action has this many readers '
                '(env, trainer, recorder)'
            ),
        ).value
        self._embedding_readers = self.declare_parameter(
            'wait_for_embedding_readers',
            0,
            ParameterDescriptor(
                description='hold the first answer until agent/embedding has this many readers'
            ),
        ).value
        for name, value in (
            ('wait_for_readers', self._readers),
            ('wait_for_embedding_readers', self._embedding_readers),
        ):
            if not isinstance(value, int) or value < 0:
                msg = f'parameter {name!r} must be an integer >= 0, got {value!r}'
                raise ValueError(msg)
        if not isinstance(ticks_ahead, int) or ticks_ahead < 0:
            msg = f"parameter 'ticks_ahead' must be an integer >= 0, got {ticks_ahead!r}"
            raise ValueError(msg)
        self._flush_s = declare_number(
            self, 'flush_timeout_s', 2.0, 'at the end, longest wait for the readers to acknowledge it all'
        )
        if self._flush_s < 0:
            msg = f"parameter 'flush_timeout_s' must be a number >= 0, got {self._flush_s!r}"
            raise ValueError(msg)
        if self._model_wait_s < 0:
            msg = f"parameter 'model_wait_s' must be a number >= 0, got {self._model_wait_s!r}"
            raise ValueError(msg)
        try:
            model = load_execution_checkpoint(Path(checkpoint))
        except ArchiveError as error:
            msg = f"parameter 'checkpoint': {error}"
            raise ValueError(msg) from error
        self._agent = LocalAgent(model, seed)
        self._checkpoint = checkpoint
        self.done: Future = Future()
        self._version = 0
        self._answered = 0
        self._pace = TrainingPace(ticks_ahead, self.get_namespace())
        self._held: AgentObservationBatch | None = None
        self._held_stamp_ns = 0
        self._learnable_from_ns = self.get_clock().now().nanoseconds
        """Ticks published before this no trainer learns from: before this agent or the trainer started."""
        self._unlearnable = 0
        self._readers_matched = False
        self._held_since = 0.0
        self._unpaced = 0
        self._released_by_new_trainer = 0
        self._env_incarnations = Incarnations()
        self._trainer_incarnations = Incarnations()
        self._env_restarts = 0
        self._trainer_seen = False
        self._trainer_left = False
        self._dropped: dict[str, int] = defaultdict(int)
        self._rejected: deque[str] = deque(maxlen=REJECTIONS_KEPT)
        self._rejected_count = 0
        self._action_pub: Publisher = self.create_publisher(
            AgentAction, topics.AGENT_ACTION, topics.answer_qos()
        )
        self._embedding_pub: Publisher | None = None
        if model.config.has_encoder:
            self._embedding_pub = self.create_publisher(
                AgentEmbedding, topics.AGENT_EMBEDDING, topics.answer_qos()
            )
        self.create_subscription(
            AgentObservation, topics.AGENT_OBSERVATION, self._on_observation, topics.live_qos()
        )
        self.create_subscription(ModelUpdate, topics.MODEL, self._on_model, topics.model_qos())
        self.create_subscription(ArenaSpec, topics.ARENA_SPEC, self._on_spec, topics.spec_qos())
        self.create_timer(0.01, self._check_held)
        config = model.config
        self.get_logger().info(f'loaded {config.method} for {config.environment} from {checkpoint}')

    def _stop_misconfigured(self, problem: str) -> None:
        config = self._agent.model.config
        if not self.done.done():
            self.done.set_exception(
                ValueError(
                    f"parameter 'checkpoint': {self._checkpoint} is a {config.method!r} model of "
                    f'{config.environment!r} (observation {config.observation_dim}, actions '
                    f'{list(config.action_sizes)}); {problem}'
                )
            )

    def _on_spec(self, msg: ArenaSpec) -> None:
        try:
            spec = decode_arena_spec(msg)
        except MessageError as error:
            self._dropped['malformed spec'] += 1
            self.get_logger().warning(f'dropped ArenaSpec (malformed): {error}')
            return
        config = self._agent.model.config
        problem = spec.mismatch(config.environment, config.observation_dim, config.action_sizes)
        if problem is not None:
            self._stop_misconfigured(f'{spec.arena} runs {spec.describe()}: {problem}')

    def _on_model(self, msg: ModelUpdate) -> None:
        try:
            update = decode_model_update(msg)
        except MessageError as error:
            self._reject(str(error))
            return
        config = self._agent.model.config
        if (update.environment, update.method) != (config.environment, config.method):
            self._stop_misconfigured(
                f'the trainer on {topics.MODEL} publishes {update.method!r} models of {update.environment!r}'
            )
            return
        reason = check_update(self._agent.model, self._version, update)
        if reason is not None:
            self._reject(reason)
            return
        apply_update(self._agent.model, update)
        self._version = update.version
        self.get_logger().debug(f'applied model version {update.version}')
        if self._trainer_incarnations.observe(msg.header.frame_id):
            # A new trainer process (a restarted one resumes from its checkpoint): it will never
            # learn from the ticks answered before it started. A killed trainer can still look
            # present on the graph until its DDS lease runs out, so this is the event to go by.
            self.get_logger().info(f'a new trainer publishes the models (version {update.version})')
            self._pace.new_trainer()
            # A trainer learns only from ticks published after it started, which is before its
            # first update (the clocks of the hosts agree to well within an agent's start-up).
            first_update_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self._learnable_from_ns = max(self._learnable_from_ns, first_update_ns)
            if self._held is not None:
                self._released_by_new_trainer += 1
        self._pace.learned(update)
        self._answer_held()  # nothing to do unless a tick is held and may now be answered

    def _ready(self) -> bool:
        """Whether every expected reader is matched (checked until it first holds)."""
        if not self._readers_matched:
            embedding_readers = (
                0 if self._embedding_pub is None else self._embedding_pub.get_subscription_count()
            )
            self._readers_matched = (
                self._action_pub.get_subscription_count() >= self._readers
                and embedding_readers >= self._embedding_readers
            )
        return self._readers_matched

    def _check_held(self) -> None:
        if self._held is not None and self._ready():
            self._answer_held()
        if self._pace.ticks_ahead:
            self._check_trainer()

    def _check_trainer(self) -> None:
        present = self.count_publishers(topics.MODEL) > 0
        if present and self._trainer_left:
            # A trainer is back: the one that left will not report learning from what it missed.
            self._trainer_left = False
            self.get_logger().info(f'a trainer is on the graph again (model version {self._version})')
            self._pace.forgive()
            if self._held is not None:
                self._released_by_new_trainer += 1
                self._answer_held()
        elif not present and self._trainer_seen and not self._trainer_left:
            self._trainer_left = True
            self.get_logger().warning('the trainer has left the graph; holding until a trainer is back')
        self._trainer_seen = self._trainer_seen or present
        if self._held is None or self._model_wait_s <= 0:
            return
        if time.monotonic() - self._held_since > self._model_wait_s:
            self._unpaced += 1
            self.get_logger().warning(
                f'no update learned from the last {self._pace.ahead} ticks within {self._model_wait_s} s '
                f'(model version {self._version}); answering anyway'
            )
            self._pace.forgive()
            self._answer_held()

    def _answer_held(self) -> None:
        if self._held is not None and self._pace.may_answer() and self._ready():
            held, self._held = self._held, None
            self._answer(held, self._held_stamp_ns)

    def _reject(self, reason: str) -> None:
        self._rejected.append(reason)
        self._rejected_count += 1
        self.get_logger().warning(f'rejected model update, keeping version {self._version}: {reason}')

    def _on_observation(self, msg: AgentObservation) -> None:
        if self._env_incarnations.observe(msg.header.frame_id):
            # A new env node took the arena: the ticks answered to the one before will never be
            # learned from, so they no longer count against the pace.
            self._env_restarts += 1
            self._pace.forgive()
            self._held = None
            self.get_logger().info('a new env node took the arena; its ticks are paced afresh')
        try:
            batch = decode_agent_observation(msg)
        except MessageError as error:
            self._drop('malformed', str(error))
            return
        expected = self._agent.model.config.observation_dim
        if batch.observation.shape[1] != expected:
            self._drop(
                'wrong observation size', f'{batch.observation.shape[1]} values per row, expected {expected}'
            )
            return
        if not (~(batch.terminated | batch.truncated)).any():
            return
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if not self._pace.may_answer() or not self._ready():
            # Training: the trainer has not learned from this arena's last ticks yet. Answering on
            # would feed it data from an ever older policy; hold the tick until it has. At the
            # start: an answer reaches only the readers matched when it is sent.
            self._held, self._held_since, self._held_stamp_ns = batch, time.monotonic(), stamp_ns
            return
        self._answer(batch, stamp_ns)

    def _answer(self, batch: AgentObservationBatch, stamp_ns: int) -> None:
        live = ~(batch.terminated | batch.truncated)
        keys = StepKeys(
            copy=batch.keys.copy[live], episode=batch.keys.episode[live], step=batch.keys.step[live]
        )
        answer = self._agent.act(
            keys.copy.astype(np.int64),
            keys.episode.astype(np.int64),
            keys.step.astype(np.int64),
            batch.observation[live],
            batch.reward[live],
        )
        stamp = self.get_clock().now().nanoseconds
        self._action_pub.publish(
            encode_agent_action(
                AgentActionBatch(
                    arena=batch.arena,
                    keys=keys,
                    action=answer.action.astype(np.int32),
                    model_version=self._version,
                ),
                stamp,
            )
        )
        if self._embedding_pub is not None and answer.mean is not None and answer.log_variance is not None:
            self._embedding_pub.publish(
                encode_agent_embedding(
                    AgentEmbeddingBatch(
                        arena=batch.arena,
                        keys=keys,
                        mean=answer.mean,
                        log_var=answer.log_variance,
                        model_version=self._version,
                    ),
                    stamp,
                )
            )
        self._answered += 1
        if stamp_ns < self._learnable_from_ns:
            # Published before this agent started (the history a restarted agent is sent: the env
            # takes an answer to the tick it holds at most, and drops the rest as stale), or
            # before the current trainer started (it drops them). Counting them against the pace
            # would hold the arena for ticks no trainer learns from, while the trainer waits for
            # the arena's next ones.
            self._unlearnable += 1
        else:
            self._pace.answered()

    def _drop(self, kind: str, reason: str) -> None:
        self._dropped[kind] += 1
        self.get_logger().warning(f'dropped AgentObservation ({kind}): {reason}')

    def flush(self) -> list[str]:
        """Wait (up to ``flush_timeout_s``) until every reader acknowledged every answer.

        Returns the topics still unacknowledged (see
        :func:`~liom_msgs_py.spinning.wait_for_acknowledgements`).
        """
        publishers = [self._action_pub, *([self._embedding_pub] if self._embedding_pub else [])]
        return wait_for_acknowledgements(publishers, self._flush_s)

    def summary(self) -> dict[str, object]:
        """What the node did, for the ``LIOM_AGENT`` line."""
        return {
            'ticks_answered': self._answered,
            'model_version': self._version,
            'dropped': dict(self._dropped),
            'rejected_models': list(self._rejected),
            'rejected_model_count': self._rejected_count,
            'unpaced_ticks': self._unpaced,
            'released_by_new_trainer': self._released_by_new_trainer,
            'env_restarts': self._env_restarts,
            'unlearnable_answers': self._unlearnable,
        }


def main(args: list[str] | None = None) -> int:
    """Spin until SIGINT or SIGTERM, then print one ``LIOM_AGENT`` JSON line."""

    def report(node: AgentNode, stopped: bool) -> int:
        summary = {**node.summary(), 'unacknowledged': node.flush()}
        print('LIOM_AGENT ' + json.dumps(summary, sort_keys=True), flush=True)
        return 0

    return run_node(
        'agent_node',
        AgentNode,
        args,
        done=lambda node: node.done,
        exit_code=report,
        summary=lambda node: node.summary(),
    )


if __name__ == '__main__':
    raise SystemExit(main())
