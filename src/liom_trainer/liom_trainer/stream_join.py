"""From keyed topic streams to learner chunks: the ROS trainer's data source, without ROS.

An arena's streams (``agent/observation``, ``agent/action``, ``opponent/observation``,
``opponent/action``) arrive in any order, message by message. :class:`TransitionJoin` joins them
exactly on (copy, episode, step) into *transitions* t = (o_t, a_t, o_-1,t, a_-1,t, r_t, end of
episode), one per copy and step; it needs no model, so a bag export reads the same transitions.
:class:`ArenaStream` is that join for a learner: it assembles T consecutive transitions of every
copy into a :class:`~liom_trainer.learner.Chunk`, the same structure the in-process rollout gives
the learner.

A transition is complete once its successor's observation is in: tick t+1 was published (the
episode goes on), or the env published a final observation (the episode ended with step t:
terminated or time limit). Tick t+1 need not be answered yet, so an agent that holds tick t+1
until the model trained on the chunk ending at t arrives (on-policy pacing) never blocks the
chunk. If tick t+1 then times out, the env publishes o_{t+1} again as a final observation and
the transition, already joined, is marked truncated there; if it was already part of a chunk
(it was that chunk's last step, bootstrapped from V(o_{t+1})), only the episode's return is closed.

The encoder state that starts each chunk, LIOM's local encoder inputs (o_t, one-hot a_{t-1},
r_{t-1}) and the value of the last observation of truncated episodes are computed here from the
trainer's own weights, replaying the steps as in-process acting would have computed them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray

from liom_agent_node.agent_model import AgentModel
from liom_agent_node.encoder import EncoderState
from liom_agent_node.inference import NumpyActing, one_hot_codes
from liom_msgs_py import topics
from liom_msgs_py.batches import (
    AgentActionBatch,
    AgentObservationBatch,
    OpponentActionBatch,
    OpponentObservationBatch,
)
from liom_trainer.learner import Chunk
from liom_trainer.time_major import stack_steps

__all__ = ['JOINED_TOPICS', 'WIDTH_KEYS', 'ArenaStream', 'Joinable', 'Transition', 'TransitionJoin']

Array = NDArray[np.float32]
Key = tuple[int, int, int]

JOINED_TOPICS = (
    topics.AGENT_OBSERVATION,
    topics.AGENT_ACTION,
    topics.OPPONENT_OBSERVATION,
    topics.OPPONENT_ACTION,
)
"""The topics (relative to an arena) whose messages a join takes."""

Joinable = AgentObservationBatch | AgentActionBatch | OpponentObservationBatch | OpponentActionBatch
"""A batch of one of :data:`JOINED_TOPICS`."""


@dataclass
class _Pending:
    observation: Array | None = None
    reward: float = 0.0
    action: NDArray[np.int64] | None = None
    model_version: int = 0
    opponent_observation: Array | None = None
    opponent_action: NDArray[np.int64] | None = None
    final: tuple[Array, float, bool, bool] | None = None
    """(observation, reward, terminated, truncated) of a final observation at this key."""


@dataclass(frozen=True)
class Transition:
    """Step t of one copy, joined across the streams."""

    copy: int
    episode: int
    step: int
    observation: Array
    previous_reward: float
    """r_{t-1} (0 at step 0)."""
    action: NDArray[np.int64]
    model_version: int
    """Version of the model that chose the action (``AgentAction.model_version``)."""
    opponent_observation: Array
    opponent_action: NDArray[np.int64]
    reward: float
    """r_t."""
    done: bool
    truncated: bool
    last_observation: Array
    """o_{t+1}: the next observation, or the episode's last one when it ended here."""


@dataclass
class _JoinedCopy:
    transitions: list[Transition] = field(default_factory=list)
    """Joined and not yet taken, in step order."""
    last_joined: Key | None = None
    """Key of the last transition joined, while its episode may still be cut by a timeout."""


@dataclass
class _EncoderCarry:
    """What acting carries from one chunk of a copy into the next."""

    hidden: Array | None = None
    cell: Array | None = None
    previous_action: Array | None = None
    previous_reward: float = 0.0


WIDTH_KEYS = ('observation', 'action', 'opponent observation', 'opponent action')
"""The streams whose row widths a join checks (an action's width is its number of components)."""


class TransitionJoin:
    """Joins one arena's streams exactly on (copy, episode, step) into transitions, copy by copy.

    Args:
        privileged: A transition waits for the opponent's observation and action too.
        widths: Row width by stream (see :data:`WIDTH_KEYS`) that messages are checked against; a
            stream not named takes the width of its first message.
        expected_by: Who expects the widths, as the error message says it (``'this model needs'``).
    """

    def __init__(
        self,
        privileged: bool,
        widths: Mapping[str, int] | None = None,
        expected_by: str = 'earlier messages had',
    ) -> None:
        unknown = set(widths or {}) - set(WIDTH_KEYS)
        if unknown:
            msg = f'no such stream: {sorted(unknown)}; the streams are {list(WIDTH_KEYS)}'
            raise ValueError(msg)
        self.privileged = privileged
        self.widths: dict[str, int] = dict(widths or {})
        """Row width by stream: as given, or as the stream's first message had it."""
        self._expected_by = expected_by
        self._pending: dict[Key, _Pending] = {}
        self._copies: dict[int, _JoinedCopy] = {}
        self.finished_returns: list[float] = []
        self._returns: dict[int, float] = {}
        self.joined = 0

    # --- input --------------------------------------------------------------------------

    def _entry(self, key: Key) -> _Pending:
        entry = self._pending.get(key)
        if entry is None:
            entry = self._pending[key] = _Pending()
        return entry

    def add(self, batch: Joinable) -> None:
        """A message of any joined topic, by its type (see the ``add_*`` methods).

        Raises:
            ValueError: Its rows are not of the expected width.
        """
        if isinstance(batch, AgentObservationBatch):
            self.add_observation(batch)
        elif isinstance(batch, AgentActionBatch):
            self.add_action(batch)
        elif isinstance(batch, OpponentObservationBatch):
            self.add_opponent_observation(batch)
        else:
            self.add_opponent_action(batch)

    def add_observation(self, batch: AgentObservationBatch) -> None:
        """A tick (live rows) or final observations (rows with a done flag).

        Raises:
            ValueError: The observations are not of the expected width.
        """
        self._check_width('observation', batch.observation.shape[1])
        for row, key in enumerate(_keys(batch.keys.copy, batch.keys.episode, batch.keys.step)):
            entry = self._entry(key)
            reward = float(batch.reward[row])
            self._copies.setdefault(key[0], _JoinedCopy())
            if batch.terminated[row] or batch.truncated[row]:
                entry.final = (
                    batch.observation[row],
                    reward,
                    bool(batch.terminated[row]),
                    bool(batch.truncated[row]),
                )
                if entry.observation is not None and self._cut_after_join(key):
                    continue
            else:
                entry.observation, entry.reward = batch.observation[row], reward
            self._settle(key)

    def add_action(self, batch: AgentActionBatch) -> None:
        """The agent's answers a_t.

        Raises:
            ValueError: The actions do not have the expected number of components.
        """
        self._check_width('action', batch.action.shape[1])
        for row, key in enumerate(_keys(batch.keys.copy, batch.keys.episode, batch.keys.step)):
            entry = self._entry(key)
            entry.action, entry.model_version = batch.action[row].astype(np.int64), batch.model_version
            self._settle(key)

    def add_opponent_observation(self, batch: OpponentObservationBatch) -> None:
        """o_-1,t.

        Raises:
            ValueError: The observations are not of the expected width.
        """
        self._check_width('opponent observation', batch.observation.shape[1])
        for row, key in enumerate(_keys(batch.keys.copy, batch.keys.episode, batch.keys.step)):
            self._entry(key).opponent_observation = batch.observation[row]
            self._settle(key)

    def add_opponent_action(self, batch: OpponentActionBatch) -> None:
        """a_-1,t.

        Raises:
            ValueError: The actions do not have the expected number of components.
        """
        self._check_width('opponent action', batch.action.shape[1])
        for row, key in enumerate(_keys(batch.keys.copy, batch.keys.episode, batch.keys.step)):
            self._entry(key).opponent_action = batch.action[row].astype(np.int64)
            self._settle(key)

    def _check_width(self, stream: str, width: int) -> None:
        expected = self.widths.setdefault(stream, width)
        if width != expected:
            msg = f'{stream} rows have {width} values, {self._expected_by} {expected}'
            raise ValueError(msg)

    @property
    def pending(self) -> int:
        """Keys seen but not yet part of a transition."""
        return len(self._pending)

    def restart(self) -> int:
        """A new env node took the arena; its episodes are numbered afresh. Close the old one's.

        Each copy's open episode ends, truncated, at its last joined transition (if that was part
        of a chunk already, only the episode's return is closed), and what is still pending (the
        ticks in flight when the old env stopped) can never complete: it is dropped. Returns how
        many keys were dropped.
        """
        dropped = len(self._pending)
        self._pending.clear()
        for copy, record in self._copies.items():
            if record.last_joined is None:
                continue
            if record.transitions:
                last = record.transitions[-1]
                if (copy, last.episode, last.step) == record.last_joined:
                    record.transitions[-1] = dataclasses.replace(last, done=True, truncated=True)
            record.last_joined = None
            self.finished_returns.append(self._returns.pop(copy, 0.0))
        return dropped

    # --- output -------------------------------------------------------------------------

    @property
    def copies(self) -> list[int]:
        """The copies seen so far, in index order."""
        return sorted(self._copies)

    def waiting(self, copy: int) -> int:
        """Transitions of ``copy`` joined and not yet taken."""
        record = self._copies.get(copy)
        return 0 if record is None else len(record.transitions)

    def take(self, copy: int, count: int | None = None) -> list[Transition]:
        """Remove and return the first ``count`` (``None``: all) waiting transitions of ``copy``.

        A timeout that later cuts the episode of a transition taken already closes only the
        episode's return (:attr:`finished_returns`), not the transition.
        """
        record = self._copies.get(copy)
        if record is None:
            return []
        end = len(record.transitions) if count is None else count
        taken = record.transitions[:end]
        del record.transitions[:end]
        return taken

    # --- joining ------------------------------------------------------------------------

    def _settle(self, key: Key) -> None:
        """Emit the transitions that ``key``'s news completes: its own, and its predecessor's."""
        copy, episode, step = key
        self._try(copy, episode, step)
        if step > 0:
            self._try(copy, episode, step - 1)

    def _try(self, copy: int, episode: int, step: int) -> None:
        key = (copy, episode, step)
        entry = self._pending.get(key)
        successor = self._pending.get((copy, episode, step + 1))
        if entry is None or successor is None or entry.observation is None or entry.action is None:
            return
        if self.privileged and (entry.opponent_observation is None or entry.opponent_action is None):
            return
        if successor.final is not None:
            last, reward, _, truncated = successor.final  # termination needs no bootstrap value
            if successor.observation is not None:  # a timeout at t+1: o_{t+1} is the last observation
                reward = successor.reward
            done = True
        elif successor.observation is not None:
            last, reward, truncated, done = successor.observation, successor.reward, False, False
        else:
            return
        # Without a decoder the opponent's data is not needed, whether or not it was published.
        opponent_observation = entry.opponent_observation if self.privileged else None
        opponent_action = entry.opponent_action if self.privileged else None
        self._copies[copy].transitions.append(
            Transition(
                copy=copy,
                episode=episode,
                step=step,
                observation=entry.observation,
                previous_reward=entry.reward,
                action=entry.action,
                model_version=entry.model_version,
                opponent_observation=np.zeros(0, np.float32)
                if opponent_observation is None
                else opponent_observation,
                opponent_action=np.zeros(0, np.int64) if opponent_action is None else opponent_action,
                reward=reward,
                done=done,
                truncated=truncated,
                last_observation=last,
            )
        )
        self.joined += 1
        self._returns[copy] = self._returns.get(copy, 0.0) + reward
        del self._pending[key]
        self._copies[copy].last_joined = None if done else key
        if done:
            self.finished_returns.append(self._returns.pop(copy))
            del self._pending[(copy, episode, step + 1)]

    def _cut_after_join(self, key: Key) -> bool:
        """A lockstep timeout at ``key`` whose predecessor was joined already: end the episode there.

        Returns whether the final observation at ``key`` was dealt with here.
        """
        copy, episode, step = key
        record = self._copies[copy]
        previous = (copy, episode, step - 1)
        if step == 0:  # cut before any step was taken: no transition belongs to it
            del self._pending[key]
            return True
        if record.last_joined != previous:
            return False  # the predecessor is still waiting for its own data
        if record.transitions and record.transitions[-1].step == step - 1:
            record.transitions[-1] = dataclasses.replace(record.transitions[-1], done=True, truncated=True)
        record.last_joined = None
        self.finished_returns.append(self._returns.pop(copy, 0.0))
        del self._pending[key]
        return True


class ArenaStream(TransitionJoin):
    """Joins one arena's streams and cuts them into chunks of ``steps`` transitions per copy.

    Args:
        model: The trainer's model (its weights are read, never changed, here).
        steps: Transitions per copy in a chunk (the rollout length T).
        bootstrap_truncated: Compute V(last observation) of truncated episodes.
        privileged: The chunks need the opponent's streams (a model with a decoder).
        opponent_widths: The opponent's observation width and number of action components, which
            its messages are checked against (``None``: against the first message of each).
    """

    def __init__(
        self,
        model: AgentModel,
        steps: int,
        bootstrap_truncated: bool,
        privileged: bool,
        opponent_widths: tuple[int, int] | None = None,
    ) -> None:
        widths = {'observation': model.config.observation_dim, 'action': len(model.config.action_sizes)}
        if opponent_widths is not None:
            widths['opponent observation'], widths['opponent action'] = opponent_widths
        super().__init__(privileged, widths, 'this model needs')
        self.model = model
        self.opponent_widths = opponent_widths
        self.acting = NumpyActing(model)
        self.steps = steps
        self.bootstrap_truncated = bootstrap_truncated
        self._carry: dict[int, _EncoderCarry] = {}
        self.chunk_steps = np.zeros((0, 0), np.int64)
        """Episode step t of every entry of the last chunk, (T, E) (for per-step evaluation)."""
        self.chunk_model_versions = np.zeros((0, 0), np.int64)
        """The model version that chose every action of the last chunk, (T, E) (policy lag)."""

    def ready(self) -> bool:
        """Every copy has ``steps`` transitions waiting."""
        copies = self.copies
        return bool(copies) and all(self.waiting(c) >= self.steps for c in copies)

    def chunk(self) -> Chunk:
        """The next T transitions of every copy (copies in index order) as a learner chunk.

        Raises:
            RuntimeError: Some copy has fewer than T transitions (see :meth:`ready`).
        """
        if not self.ready():
            msg = 'not every copy has a full chunk of transitions yet'
            raise RuntimeError(msg)
        indices = self.copies
        rows = [self.take(c, self.steps) for c in indices]
        copies = [self._carry.setdefault(c, _EncoderCarry()) for c in indices]
        self.chunk_steps = np.array([[row[t].step for row in rows] for t in range(self.steps)], np.int64)
        self.chunk_model_versions = np.array(
            [[row[t].model_version for row in rows] for t in range(self.steps)], np.int64
        )
        config = self.model.config
        sizes = config.action_sizes
        n = len(copies)
        has_encoder = config.has_encoder and config.local_inputs is not None
        lstm = config.lstm_size
        for c in copies:
            if c.hidden is None:
                c.hidden, c.cell = np.zeros(lstm, np.float32), np.zeros(lstm, np.float32)
                c.previous_action = np.zeros(sum(sizes), np.float32)
        hidden = np.stack([c.hidden for c in copies])  # type: ignore[misc]
        cell = np.stack([c.cell for c in copies])  # type: ignore[misc]
        initial = (
            EncoderState(torch.from_numpy(hidden.copy()), torch.from_numpy(cell.copy()))
            if has_encoder
            else None
        )
        previous_action = np.stack([c.previous_action for c in copies]).astype(np.float32)  # type: ignore[misc]
        previous_reward = np.array([c.previous_reward for c in copies], np.float32)
        observations, starts, encoder_inputs, truncation, bootstrapped = [], [], [], [], []
        state = (hidden, cell)
        for t in range(self.steps):
            step = [row[t] for row in rows]
            observation = np.stack([s.observation for s in step])
            start = np.array([s.step == 0 for s in step])
            previous_action[start] = 0.0
            previous_reward[start] = 0.0
            state = (state[0] * ~start[:, None], state[1] * ~start[:, None])
            value = np.zeros(n, np.float32)
            encoder_input = None
            if has_encoder and config.local_inputs is not None:
                encoder_input = config.local_inputs.build(observation, previous_action, previous_reward)
                encoder_inputs.append(encoder_input)
            out = self.acting.step(encoder_input, observation, state if has_encoder else None)
            if out.hidden is not None and out.cell is not None:
                state = (out.hidden, out.cell)
            action = np.stack([s.action for s in step])
            previous_action = one_hot_codes(action, sizes)
            previous_reward = np.array([s.reward for s in step], np.float32)
            truncated = np.array([s.done and s.truncated for s in step]) & self.bootstrap_truncated
            if truncated.any():
                last = np.stack([s.last_observation for s in step])[truncated]
                inputs = None
                if has_encoder and config.local_inputs is not None:
                    inputs = config.local_inputs.build(
                        last, previous_action[truncated], previous_reward[truncated]
                    )
                final_state = (state[0][truncated], state[1][truncated]) if has_encoder else None
                value[truncated] = self.acting.step(inputs, last, final_state).value
            observations.append(observation)
            starts.append(start)
            truncation.append(value)
            bootstrapped.append(truncated)
        last_step = [row[-1] for row in rows]
        end = np.array([s.done for s in last_step])
        bootstrap_observation = np.stack([s.last_observation for s in last_step])
        previous_action[end] = 0.0
        previous_reward[end] = 0.0
        # The state is kept as it is: the next chunk starts those rows with episode_start, which
        # zeroes it, as in-process acting does.
        observations.append(bootstrap_observation)
        starts.append(end)
        if has_encoder and config.local_inputs is not None:
            encoder_inputs.append(
                config.local_inputs.build(bootstrap_observation, previous_action, previous_reward)
            )
        for index, c in enumerate(copies):
            c.hidden, c.cell = state[0][index].copy(), state[1][index].copy()
            c.previous_action = previous_action[index].copy()
            c.previous_reward = float(previous_reward[index])

        def column(name: str) -> list[NDArray[np.generic]]:
            return [np.stack([getattr(row[t], name) for row in rows]) for t in range(self.steps)]

        return Chunk(
            encoder_input=torch.from_numpy(stack_steps(encoder_inputs)) if encoder_inputs else None,
            observation=torch.from_numpy(stack_steps(observations)),
            episode_start=torch.from_numpy(stack_steps(starts)),
            action=torch.from_numpy(stack_steps(column('action')).astype(np.int64)),
            reward=torch.from_numpy(
                np.array(
                    [[s.reward for s in (row[t] for row in rows)] for t in range(self.steps)], np.float32
                )
            ),
            done=torch.from_numpy(np.array([[row[t].done for row in rows] for t in range(self.steps)])),
            truncation_value=torch.from_numpy(stack_steps(truncation)),
            truncated=torch.from_numpy(stack_steps(bootstrapped)),
            opponent_observation=torch.from_numpy(
                stack_steps(column('opponent_observation')).astype(np.float32)
            ),
            opponent_action=torch.from_numpy(stack_steps(column('opponent_action')).astype(np.int64)),
            initial_state=initial,
        )


def _keys(copy: NDArray[np.uint32], episode: NDArray[np.uint64], step: NDArray[np.uint32]) -> list[Key]:
    return list(zip(copy.tolist(), episode.tolist(), step.tolist(), strict=True))
