"""The trainer node: learns from the topics of any number of arenas and publishes model updates.

For each arena namespace in ``arenas`` it subscribes to ``<arena>/agent/observation`` and
``<arena>/agent/action`` and, for LIOM (whose decoder needs the opponent), to
``<arena>/opponent/observation`` and ``<arena>/opponent/action``. The streams of each arena are
joined exactly on (copy, episode, step) into learner chunks (:mod:`liom_trainer.stream_join`)
and every chunk is one :meth:`Learner.update`: the same update as ``liom train``, fed from DDS.
Arenas may run on other hosts of the same DDS domain; they only have to be named here.

Every ``publish_every_updates`` updates it publishes the model on the transient-local
``/liom/model``; every ``checkpoint_every_updates`` (and at the end) it writes the training
checkpoint and the execution checkpoint to ``run_dir``. Started again on the same ``run_dir`` it
resumes from there, numbering its models above any it may have published after that checkpoint. It stops
after ``total_steps`` joined environment steps, printing one ``LIOM_TRAINER`` JSON line.

With ``embedding_view_hz`` > 0 (LIOM only; off by default) it also reads each arena's
``agent/embedding`` and publishes ``<arena>/embedding_markers`` that often: mu(z) of the arena's
last ``embedding_view_episodes`` episodes on their first two principal components, coloured by
the opponent its ``opponent/episode`` names (:mod:`liom_trainer.embedding_view`). With
``tensorboard_dir`` it logs, at every checkpoint, the losses and entropy of the updates since the
previous one, the training episodes' return, steps/s and the policy lag for TensorBoard
(:mod:`liom_trainer.tensorboard_log`).

It reads each arena's ``env/spec``: an arena whose environment or sizes differ from the
trainer's stops it with exit code 2 and a message naming both sides (after writing its
checkpoint, if it has learned anything).

Training settings are the :class:`~liom_trainer.config.TrainConfig` fields, each a parameter
with the same name, type and default; ``method`` must be ``liom`` or ``nom`` (models the agent
node can run).

A2C learns from the policy it updates. Each publication names the arena of every chunk learned
from since the previous one (``ModelUpdate.trained_arenas``) and how many chunks of each arena it
has learned from in all (``learned_chunks``: the model topic keeps only the latest update, and an
agent that missed one, as one across a network did, would otherwise wait forever for it), and an
agent node with
``ticks_ahead`` holds its arena's next tick until the trainer has learned from all but that many
of its answered ticks (:class:`~liom_agent_node.local_agent.TrainingPace`). The summary line
reports the resulting policy lag: the updates between the model that chose an action and the one
that learns from it (0 with ``ticks_ahead`` = T, about 1 with 2T). Where the arenas outran the
trainer (an earlier pacing rule, two arenas; ad hoc runs: mean lag 53 and 87 updates) LIOM
collapsed to a fixed policy, return -55 on speaker-listener against -29 untrained.
"""

from __future__ import annotations

import dataclasses
import json
import time
import uuid
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.task import Future
from visualization_msgs.msg import MarkerArray

from liom_agent_node.agent_model import save_execution_checkpoint
from liom_agent_node.local_agent import model_update
from liom_env_node.environments import load_environment
from liom_msgs.msg import (
    AgentAction,
    AgentEmbedding,
    AgentObservation,
    ArenaSpec,
    ModelUpdate,
    OpponentAction,
    OpponentEpisode,
    OpponentObservation,
)
from liom_msgs_py import (
    MessageError,
    declare_number,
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
from liom_msgs_py.archive import ArchiveError
from liom_msgs_py.arena_spec import decode_arena_spec
from liom_msgs_py.publishers import Incarnations
from liom_trainer.checkpoint import (
    TrainingProgress,
    load_training_checkpoint,
    read_checkpoint_config,
    save_training_checkpoint,
)
from liom_trainer.config import TrainConfig, field_help
from liom_trainer.embedding_markers import embedding_markers
from liom_trainer.embedding_view import EmbeddingWindow
from liom_trainer.learner import METRICS
from liom_trainer.methods import method
from liom_trainer.run_lock import RunDirectoryBusyError, RunDirectoryLock
from liom_trainer.stream_join import ArenaStream
from liom_trainer.tensorboard_log import TensorBoardLog
from liom_trainer.training import build_learner, configure_compute

__all__ = ['TrainerNode', 'main']

_EXECUTABLE_METHODS = ('liom', 'nom')
_ENV_TOPICS = (topics.AGENT_OBSERVATION, topics.OPPONENT_OBSERVATION, topics.OPPONENT_ACTION)
"""The joined topics the env node publishes: the id in their headers tells a restarted env."""


class TrainerNode(Node):
    """Trains one agent from the streams of the named arenas."""

    def __init__(self) -> None:
        """Declare the parameters, build or resume the learner, subscribe, publish the first model."""
        super().__init__('trainer_node')
        values: dict[str, Any] = {}
        # The preset (for its environment) gives every other parameter its default.
        for name in ('env', 'preset'):
            values[name] = self.declare_parameter(
                name, getattr(TrainConfig, name), ParameterDescriptor(description=field_help(name))
            ).value
        try:
            base = TrainConfig.from_preset(values['preset'], env=values['env'])
        except ValueError as error:
            msg = f'bad training parameter: {error}'
            raise ValueError(msg) from error
        for f in dataclasses.fields(TrainConfig):
            if f.name in ('opponent_ids', 'env', 'preset'):
                continue  # the env nodes choose their opponents
            default = getattr(base, f.name)
            if isinstance(default, float):
                values[f.name] = declare_number(self, f.name, default, field_help(f.name))
                continue
            values[f.name] = self.declare_parameter(
                f.name, default, ParameterDescriptor(description=field_help(f.name))
            ).value
        arenas = list(
            self.declare_parameter(
                'arenas',
                ['/arena_0'],
                ParameterDescriptor(description='namespaces of the env nodes to learn from'),
            ).value
        )
        run_dir = str(
            self.declare_parameter(
                'run_dir',
                'runs/ros',
                ParameterDescriptor(description='checkpoints go here; resumed from if present'),
            ).value
        )
        self._publish_every = int(
            self.declare_parameter(
                'publish_every_updates',
                1,
                ParameterDescriptor(description='updates between model publications'),
            ).value
        )
        self._checkpoint_every = int(
            self.declare_parameter(
                'checkpoint_every_updates',
                500,
                ParameterDescriptor(description='updates between checkpoints (also written at the end)'),
            ).value
        )
        view_hz = declare_number(
            self, 'embedding_view_hz', 0.0, "publish each arena's embedding view this often (0: off)"
        )
        view_episodes = int(
            self.declare_parameter(
                'embedding_view_episodes',
                50,
                ParameterDescriptor(description='episodes the embedding view projects, the most recent'),
            ).value
        )
        tensorboard_dir = str(
            self.declare_parameter(
                'tensorboard_dir',
                '',
                ParameterDescriptor(description='log losses, return and steps/s here at each checkpoint'),
            ).value
        )
        if values['method'] not in _EXECUTABLE_METHODS:
            allowed = ', '.join(_EXECUTABLE_METHODS)
            msg = f"parameter 'method' must be one of {allowed}, got {values['method']!r}"
            raise ValueError(msg)
        if not arenas or any(not a.startswith('/') for a in arenas):
            msg = f"parameter 'arenas' must list absolute namespaces such as '/arena_0', got {arenas}"
            raise ValueError(msg)
        if self._publish_every < 1:
            msg = f"parameter 'publish_every_updates' must be >= 1, got {self._publish_every}"
            raise ValueError(msg)
        if self._checkpoint_every < 1:
            msg = f"parameter 'checkpoint_every_updates' must be >= 1, got {self._checkpoint_every}"
            raise ValueError(msg)
        if view_hz < 0:
            msg = f"parameter 'embedding_view_hz' must be a number >= 0, got {view_hz}"
            raise ValueError(msg)
        if view_episodes < 1:
            msg = f"parameter 'embedding_view_episodes' must be >= 1, got {view_episodes}"
            raise ValueError(msg)
        if view_hz > 0 and not method(values['method']).has_opponent_model:
            msg = f"parameter 'embedding_view_hz': method {values['method']!r} has no embedding to show"
            raise ValueError(msg)
        try:
            config = TrainConfig(**values)
            spec = load_environment(config.env)
        except ValueError as error:
            msg = f'bad training parameter: {error}'
            raise ValueError(msg) from error
        configure_compute(config)
        self._config = config
        self._run_dir = Path(run_dir)
        self._run_dir.mkdir(parents=True, exist_ok=True)
        try:
            self._run_lock = RunDirectoryLock(self._run_dir)
        except RunDirectoryBusyError as error:
            msg = f"parameter 'run_dir': {error}"
            raise RunDirectoryBusyError(msg) from None
        self._checkpoint = self._run_dir / 'checkpoint.npz'
        self._learner = build_learner(config, spec, spec.spaces())
        self._progress = TrainingProgress(0, 0, 0, 0, 0, 0.0)
        if self._checkpoint.exists():
            try:
                stored = read_checkpoint_config(self._checkpoint)
                differences = stored.differences(config)
                if differences:
                    changed = '; '.join(differences)
                    msg = f"parameter 'run_dir': {run_dir} holds a run with other settings ({changed})"
                    raise ValueError(msg)
                self._progress = load_training_checkpoint(self._checkpoint, self._learner)
            except ArchiveError as error:
                msg = f"parameter 'run_dir': {error}"
                raise ValueError(msg) from error
            self._learner.generator.manual_seed(config.seed + self._progress.updates)
            # The run may have published up to checkpoint_every models after its last checkpoint.
            self._progress = dataclasses.replace(
                self._progress, model_version_base=self._progress.model_version_base + self._checkpoint_every
            )
            save_training_checkpoint(self._checkpoint, config, self._learner, self._progress)
            self.get_logger().info(
                f'resuming {run_dir} at update {self._progress.updates}, step {self._progress.step}'
            )
        self._board: TensorBoardLog | None = None
        if tensorboard_dir:
            try:
                # What a run killed after its checkpoint logged is hidden: it is learned again.
                resumed_at = self._progress.step + 1 if self._progress.updates else 0
                self._board = TensorBoardLog(Path(tensorboard_dir), first_step=resumed_at)
            except ValueError as error:
                msg = f"parameter 'tensorboard_dir': {error}"
                raise ValueError(msg) from error
        self._metrics = np.zeros(len(METRICS))
        self._metric_updates = 0
        self._logged_at = (self._progress.step, self._progress.wall_time)
        # The topics' writers keep a history for readers that match late; what they published
        # before this trainer started (a restart) is not learned from. Stamps of other hosts
        # are compared with this one's clock: keep the hosts' clocks synchronised.
        self._start_ns = self.get_clock().now().nanoseconds
        privileged = method(config.method).has_opponent_model
        self.done: Future = Future()
        self._spec = spec
        self._streams: dict[str, ArenaStream] = {}
        self._dropped: dict[str, int] = defaultdict(int)
        self._received: dict[str, int] = defaultdict(int)
        self._views: dict[str, tuple[EmbeddingWindow, Publisher]] = {}
        self._views_published = 0
        for arena in arenas:
            stream = ArenaStream(
                self._learner.model,
                config.rollout_length,
                config.bootstrap_truncated,
                privileged,
                self._learner.opponent_widths,
            )
            self._streams[arena] = stream
            window = None
            if view_hz > 0:
                window = EmbeddingWindow(view_episodes)
                view = self.create_publisher(
                    MarkerArray, f'{arena}/{topics.EMBEDDING_MARKERS}', topics.view_qos()
                )
                self._views[arena] = (window, view)
                self._subscribe(
                    arena,
                    AgentEmbedding,
                    topics.AGENT_EMBEDDING,
                    decode_agent_embedding,
                    window.add_embeddings,
                    topics.answer_qos(),
                )
            self.create_subscription(
                ArenaSpec, f'{arena}/{topics.ARENA_SPEC}', self._on_spec, topics.spec_qos()
            )
            self._subscribe(
                arena,
                AgentObservation,
                topics.AGENT_OBSERVATION,
                decode_agent_observation,
                stream.add_observation,
                topics.stream_qos(),
            )
            self._subscribe(
                arena,
                AgentAction,
                topics.AGENT_ACTION,
                decode_agent_action,
                stream.add_action,
                topics.answer_qos(),
            )
            if privileged:
                self._subscribe(
                    arena,
                    OpponentObservation,
                    topics.OPPONENT_OBSERVATION,
                    decode_opponent_observation,
                    stream.add_opponent_observation,
                    topics.stream_qos(),
                )
                self._subscribe(
                    arena,
                    OpponentAction,
                    topics.OPPONENT_ACTION,
                    decode_opponent_action,
                    stream.add_opponent_action,
                    topics.stream_qos(),
                )
                # Not learned from (the identity is for evaluation and the embedding view); read
                # also so that an env node waiting for a reader of every opponent topic starts.
                self._subscribe(
                    arena,
                    OpponentEpisode,
                    topics.OPPONENT_EPISODE,
                    decode_opponent_episode,
                    (lambda batch: None) if window is None else window.add_opponents,
                    topics.stream_qos(),
                )
        self._model_pub = self.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
        self._started = time.perf_counter()
        self._returns: list[float] = []
        self._trained_arenas: list[str] = []
        self._env_incarnations = {arena: Incarnations() for arena in arenas}
        self._trainer_id = uuid.uuid4().hex
        self._env_restarts = dict.fromkeys(arenas, 0)
        self._steps_lost_at_env_restarts = dict.fromkeys(arenas, 0)
        """Per arena: the ticks in flight when its env stopped, which never became transitions."""
        self._learned_chunks: dict[str, int] = dict.fromkeys(arenas, 0)
        """Chunks learned from per arena since this node started (in every model update)."""
        """The arena of every chunk learned from since the last publication."""
        self._lag = {'sum': 0, 'steps': 0, 'max': 0}
        """Policy lag of the steps learned from: updates between the acting and the learning model."""
        self._publish()
        if view_hz > 0:
            self.create_timer(1.0 / view_hz, self._publish_views)
        self.get_logger().info(
            f'training {config.method} on {config.env} from {len(arenas)} arena(s) {arenas}, '
            f'{config.total_steps:,} steps'
        )

    def _on_spec(self, msg: ArenaSpec) -> None:
        try:
            arena = decode_arena_spec(msg)
        except MessageError as error:
            self._drop('env/spec malformed', str(error))
            return
        config = self._config
        spaces = self._spec.spaces()
        opponent = (spaces.opponent_observation_dim, tuple(spaces.opponent_action_sizes))
        problem = arena.mismatch(
            self._spec.name,
            spaces.controlled_observation_dim,
            tuple(spaces.controlled_action_sizes),
            opponent if method(config.method).has_opponent_model else None,
        )
        if problem is None or self.done.done():
            return
        if self._progress.updates:
            self.close()  # what was learned from the other arenas is kept
        self.done.set_exception(
            ValueError(
                f"parameter 'env': this trainer trains {config.method!r} on {self._spec.name!r}; "
                f'{arena.arena} runs {arena.describe()}: {problem}'
            )
        )

    def _subscribe(
        self,
        arena: str,
        message_type: Any,
        topic: str,
        decode: Callable[[Any], Any],
        add: Callable[[Any], None],
        qos: Any,
    ) -> None:
        name = f'{arena}/{topic}'

        def receive(msg: Any) -> None:
            self._received[name] += 1
            if msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec < self._start_ns:
                self._dropped[f'{topic} from before the start'] += 1
                return
            if topic in _ENV_TOPICS and self._env_incarnations[arena].observe(msg.header.frame_id):
                # A restarted env numbers its episodes afresh: the old one's open episodes end
                # here, and its ticks in flight can never complete.
                lost = self._streams[arena].restart()
                self._env_restarts[arena] += 1
                self._steps_lost_at_env_restarts[arena] += lost
                self.get_logger().warning(
                    f'a new env node took {arena}: its open episodes end truncated, '
                    f'{lost} steps in flight are dropped'
                )
            try:
                batch = decode(msg)
            except MessageError as error:
                self._drop(f'{topic} malformed', str(error))
                return
            if batch.arena != arena:
                self._drop(f'{topic} other arena', f'{batch.arena!r} on {name}')
                return
            try:
                add(batch)
            except (ValueError, IndexError) as error:
                self._drop(f'{topic} does not fit', str(error))
                return
            self._train(arena)

        self.create_subscription(message_type, name, receive, qos)

    def _drop(self, kind: str, reason: str) -> None:
        self._dropped[kind] += 1
        self.get_logger().warning(f'dropped message ({kind}): {reason}')

    def _train(self, arena: str) -> None:
        stream = self._streams[arena]
        while stream.ready() and not self.done.done():
            chunk = stream.chunk()
            acted = stream.chunk_model_versions
            # Version 0 is the agent's own checkpoint, before any update of this trainer.
            lag = self._current_version() - acted[acted > 0]
            if lag.size:
                self._lag['sum'] += int(lag.sum())
                self._lag['steps'] += lag.size
                self._lag['max'] = max(self._lag['max'], int(lag.max()))
            self._metrics += self._learner.update(chunk)
            self._metric_updates += 1
            self._trained_arenas.append(arena)
            self._learned_chunks[arena] += 1
            steps = chunk.action.shape[0] * chunk.action.shape[1]
            finished = stream.finished_returns
            self._returns = (self._returns + finished)[-100:]
            p = self._progress
            self._progress = dataclasses.replace(
                p, step=p.step + steps, updates=p.updates + 1, episodes=p.episodes + len(finished)
            )
            stream.finished_returns = []
            if self._progress.step >= self._config.total_steps:
                self._publish(checkpoint=True)
                self.done.set_result(True)
            elif self._progress.updates % self._publish_every == 0:
                self._publish(checkpoint=self._progress.updates % self._checkpoint_every == 0)

    def _publish(self, checkpoint: bool = True) -> None:
        progress = dataclasses.replace(
            self._progress, wall_time=self._progress.wall_time + time.perf_counter() - self._started
        )
        self._started = time.perf_counter()
        self._progress = progress
        version = self._current_version()
        if checkpoint:
            save_training_checkpoint(self._checkpoint, self._config, self._learner, progress)
            save_execution_checkpoint(self._run_dir / 'agent.npz', self._learner.model)
            self._log_figures(progress)
        update = encode_model_update(
            model_update(
                self._learner.model,
                version,
                tuple(self._trained_arenas),
                self._config.rollout_length,
                self._learned_chunks,
            ),
            self.get_clock().now().nanoseconds,
        )
        # Names this trainer process: an agent tells a restarted trainer by it (liom_msgs_py.publishers).
        update.header.frame_id = self._trainer_id
        self._model_pub.publish(update)
        self._trained_arenas = []
        if checkpoint:
            recent = f'{np.mean(self._returns):.2f}' if self._returns else 'n/a'
            self.get_logger().info(
                f'model version {version}: step {progress.step:,}, updates {progress.updates}, '
                f'mean return of the last 100 episodes {recent} (checkpoint written)'
            )

    def _log_figures(self, progress: TrainingProgress) -> None:
        """Log the figures since the last checkpoint for TensorBoard (checkpoints with updates only)."""
        if self._board is None or self._metric_updates == 0:
            return
        step, wall_time = self._logged_at
        elapsed = progress.wall_time - wall_time
        lag = self._lag
        figures = {
            **dict(zip(METRICS, (self._metrics / self._metric_updates).tolist(), strict=True)),
            'train_return_mean': float(np.mean(self._returns)) if self._returns else float('nan'),
            'steps_per_second': (progress.step - step) / elapsed if elapsed > 0 else float('nan'),
            'policy_lag_mean': lag['sum'] / lag['steps'] if lag['steps'] else float('nan'),
            'updates': progress.updates,
            'episodes': progress.episodes,
        }
        self._board.add_scalars(progress.step, figures)
        self._metrics[:] = 0.0
        self._metric_updates = 0
        self._logged_at = (progress.step, progress.wall_time)

    def _publish_views(self) -> None:
        stamp = self.get_clock().now().nanoseconds
        for arena, (window, publisher) in self._views.items():
            points = window.points()
            if points is not None:
                publisher.publish(embedding_markers(points, stamp, arena))
                self._views_published += 1

    def _current_version(self) -> int:
        """The version under which the current weights are (or would be) published."""
        return self._progress.model_version_base + self._progress.updates + 1

    def summary(self) -> dict[str, object]:
        """What the node did, for the ``LIOM_TRAINER`` line."""
        p = self._progress
        lag = self._lag
        return {
            'policy_lag_mean': round(lag['sum'] / lag['steps'], 3) if lag['steps'] else None,
            'policy_lag_max': lag['max'] if lag['steps'] else None,
            'steps': p.step,
            'updates': p.updates,
            'episodes': p.episodes,
            'wall_time_s': round(p.wall_time, 3),
            'recent_return': float(np.mean(self._returns)) if self._returns else None,
            'received': dict(self._received),
            'env_restarts': dict(self._env_restarts),
            'steps_lost_at_env_restarts': dict(self._steps_lost_at_env_restarts),
            'dropped': dict(self._dropped),
            'pending': {arena: stream.pending for arena, stream in self._streams.items()},
            'embedding_views': self._views_published,
        }

    def close(self) -> None:
        """Write the final checkpoint (also when stopped by a signal)."""
        self._publish()

    def destroy_node(self) -> None:
        """Destroy the node and let its run directory go to the next trainer."""
        super().destroy_node()
        self._run_lock.release()


def main(args: list[str] | None = None) -> int:
    """Train until ``total_steps`` or a signal; checkpoint; print one ``LIOM_TRAINER`` JSON line."""

    def report(node: TrainerNode, stopped: bool) -> int:
        if stopped:
            node.close()
        print('LIOM_TRAINER ' + json.dumps(node.summary(), sort_keys=True), flush=True)
        return 0

    return run_node(
        'trainer_node',
        TrainerNode,
        args,
        done=lambda node: node.done,
        exit_code=report,
        summary=lambda node: node.summary(),
    )


if __name__ == '__main__':
    raise SystemExit(main())
