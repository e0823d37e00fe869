"""An arena's announcement of what it runs, and the check every joining node makes against it.

The env node publishes one :class:`ArenaSpec` on ``env/spec`` when it starts. An agent or trainer
whose model was made for another environment, or for other sizes, would otherwise drop every
message it gets (or be dropped) without ever stopping; with the spec it stops at once, with a
message naming both sides. A second env node in the same arena sees the first one's spec and
stops too: two lockstep loops on one set of topics drop each other's answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from liom_msgs.msg import ArenaSpec as ArenaSpecMessage
from liom_msgs_py.errors import MessageError

__all__ = ['ArenaSpec', 'decode_arena_spec', 'encode_arena_spec']


@dataclass(frozen=True)
class ArenaSpec:
    """What one arena runs (see ``ArenaSpec.msg``)."""

    arena: str
    env_id: str
    """Unique per env node process."""
    started_ns: int
    """When the env node started: of two env nodes in one arena the earlier keeps it."""
    environment: str
    copies: int
    observation_dim: int
    action_sizes: tuple[int, ...]
    opponent_observation_dim: int
    opponent_action_sizes: tuple[int, ...]

    def describe(self) -> str:
        """The environment and its sizes, as a mismatch message names them."""
        return (
            f'{self.environment!r} (observation {self.observation_dim}, actions {list(self.action_sizes)}, '
            f'opponent observation {self.opponent_observation_dim}, '
            f'opponent actions {list(self.opponent_action_sizes)})'
        )

    def precedes(self, other: ArenaSpec) -> bool:
        """Whether this env node came first (earlier start; the smaller id on a tie)."""
        return (self.started_ns, self.env_id) < (other.started_ns, other.env_id)

    def mismatch(
        self,
        environment: str,
        observation_dim: int,
        action_sizes: tuple[int, ...],
        opponent: tuple[int, tuple[int, ...]] | None = None,
    ) -> str | None:
        """What differs between this arena and a model of ``environment`` with these sizes.

        ``opponent`` (observation width, action sizes) is compared when given (a trainer's model
        with a decoder); ``None`` if everything fits.
        """
        differences = []
        if environment != self.environment:
            differences.append(f'environment {environment!r} vs {self.environment!r}')
        if observation_dim != self.observation_dim:
            differences.append(f'observation width {observation_dim} vs {self.observation_dim}')
        if tuple(action_sizes) != self.action_sizes:
            differences.append(f'action sizes {list(action_sizes)} vs {list(self.action_sizes)}')
        if opponent is not None:
            if opponent[0] != self.opponent_observation_dim:
                differences.append(
                    f'opponent observation width {opponent[0]} vs {self.opponent_observation_dim}'
                )
            if tuple(opponent[1]) != self.opponent_action_sizes:
                differences.append(
                    f'opponent action sizes {list(opponent[1])} vs {list(self.opponent_action_sizes)}'
                )
        return '; '.join(differences) or None


def encode_arena_spec(spec: ArenaSpec) -> ArenaSpecMessage:
    """The ROS message of ``spec``."""
    msg = ArenaSpecMessage()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(spec.started_ns, 1_000_000_000)
    msg.arena = spec.arena
    msg.env_id = spec.env_id
    msg.environment = spec.environment
    msg.copies = spec.copies
    msg.observation_dim = spec.observation_dim
    msg.action_sizes = np.asarray(spec.action_sizes, np.uint32)
    msg.opponent_observation_dim = spec.opponent_observation_dim
    msg.opponent_action_sizes = np.asarray(spec.opponent_action_sizes, np.uint32)
    return msg


def decode_arena_spec(msg: ArenaSpecMessage) -> ArenaSpec:
    """The spec carried by ``msg``; raise :class:`MessageError` if it cannot describe an arena."""
    action_sizes = tuple(int(v) for v in msg.action_sizes)
    opponent_action_sizes = tuple(int(v) for v in msg.opponent_action_sizes)
    if not msg.env_id or not msg.environment:
        raise MessageError('ArenaSpec needs an env_id and an environment')
    if msg.copies < 1 or msg.observation_dim < 1 or not action_sizes or min(action_sizes) < 1:
        msg_text = (
            f'ArenaSpec of {msg.arena!r} has copies {msg.copies}, observation width '
            f'{msg.observation_dim} and action sizes {list(action_sizes)}; each must be positive'
        )
        raise MessageError(msg_text)
    return ArenaSpec(
        arena=msg.arena,
        env_id=msg.env_id,
        started_ns=msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
        environment=msg.environment,
        copies=int(msg.copies),
        observation_dim=int(msg.observation_dim),
        action_sizes=action_sizes,
        opponent_observation_dim=int(msg.opponent_observation_dim),
        opponent_action_sizes=opponent_action_sizes,
    )
