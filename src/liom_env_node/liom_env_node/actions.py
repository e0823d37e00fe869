"""Discrete action spaces as component sizes, and the checks every environment applies to actions.

Every environment here acts with one or more discrete components: speaker-listener's listener has
one component of size 5, double speaker-listener has two (movement 5, message 5), level-based
foraging one of size 6. A batch of actions is an integer array of shape ``(copies, components)``,
the layout ``liom_msgs/AgentAction`` carries. An action outside its space is an error that names
the agent, the value and the space; it is never mapped to a no-op.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

__all__ = [
    'action_sizes',
    'check_action',
    'check_actions',
    'check_agent_actions',
    'describe_sizes',
]


def action_sizes(space: spaces.Space[Any], agent: str) -> tuple[int, ...]:
    """Return the component sizes of a discrete gymnasium action space.

    Args:
        space: A ``Discrete`` (start 0) or ``MultiDiscrete`` (1-D, start 0) space.
        agent: Agent the space belongs to, for the error message.

    Returns:
        One size per action component.

    Raises:
        ValueError: The space is of another kind, which the learner cannot act in.
    """
    if isinstance(space, spaces.Discrete) and int(space.start) == 0:
        return (int(space.n),)
    if isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1 and not np.any(space.start):
        return tuple(int(n) for n in space.nvec)
    msg = (
        f'{agent}: action space {space} is not supported; use Discrete(n) or a 1-D MultiDiscrete '
        'starting at 0'
    )
    raise ValueError(msg)


def describe_sizes(sizes: tuple[int, ...]) -> str:
    """Name an action space given by its component sizes the way gymnasium prints it."""
    if len(sizes) == 1:
        return f'Discrete({sizes[0]})'
    return f'MultiDiscrete({list(sizes)})'


def check_actions(agent: str, actions: object, sizes: tuple[int, ...], copies: int) -> NDArray[np.int64]:
    """Validate a batch of actions and return it as an ``int64`` array of shape ``(copies, components)``.

    Args:
        agent: Agent the actions are for, named in the error.
        actions: Array-like of shape ``(copies, len(sizes))`` with integer entries.
        sizes: Component sizes of the agent's action space.
        copies: Number of environment copies the batch must cover.

    Returns:
        The actions as a fresh ``int64`` array.

    Raises:
        ValueError: Wrong shape, a non-integer entry, or an entry outside its component's range.
    """
    array = np.asarray(actions)
    expected = (copies, len(sizes))
    if array.shape != expected:
        msg = (
            f'{agent}: actions of shape {array.shape} do not fit {describe_sizes(sizes)} for {copies} '
            f'copies: expected shape {expected}'
        )
        raise ValueError(msg)
    if array.dtype.kind not in 'iu':
        msg = f'{agent}: actions must be integers for {describe_sizes(sizes)}, got dtype {array.dtype}'
        raise ValueError(msg)
    result = array.astype(np.int64)
    outside = (result < 0) | (result >= sizes)
    if outside.any():
        copy = int(np.flatnonzero(outside.any(axis=1))[0])
        value = result[copy].tolist()
        shown = value if len(sizes) > 1 else value[0]
        msg = f'{agent}: action {shown} (copy {copy}) is outside the action space {describe_sizes(sizes)}'
        raise ValueError(msg)
    return result


def check_action(agent: str, action: object, space: spaces.Space[Any]) -> None:
    """Validate one PettingZoo action against the agent's gymnasium space.

    Raises:
        ValueError: The action has the wrong shape or type, or lies outside ``space``.
    """
    if isinstance(space, spaces.MultiDiscrete):
        array = np.asarray(action)
        if array.shape != space.shape:
            shape = array.shape
            msg = (
                f'{agent}: action {action!r} has shape {shape}; the action space {space} needs {space.shape}'
            )
            raise ValueError(msg)
    if not space.contains(action):
        msg = f'{agent}: action {action!r} is outside the action space {space}'
        raise ValueError(msg)


def check_agent_actions(
    agents: Sequence[str], actions: Mapping[str, object], action_space: Callable[[str], spaces.Space[Any]]
) -> None:
    """Validate a PettingZoo joint action: one valid action for every live agent, and no others.

    Args:
        agents: The live agents, each of which must act.
        actions: The joint action, by agent.
        action_space: The environment's ``action_space`` method.

    Raises:
        ValueError: An agent's action is missing or invalid, or an action names an agent not in play.
    """
    for agent in agents:
        if agent not in actions:
            msg = f'{agent}: no action given (actions were given for {sorted(actions)})'
            raise ValueError(msg)
        check_action(agent, actions[agent], action_space(agent))
    unknown = sorted(set(actions) - set(agents))
    if unknown:
        msg = f'{unknown[0]}: not an agent of this episode (agents are {list(agents)})'
        raise ValueError(msg)
