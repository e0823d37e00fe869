"""What an environment is to the rest of LIOM on ROS 2, the built-in three, and how to plug in your own.

An :class:`EnvironmentSpec` tells training and the env node everything they need: how to build
the PettingZoo ``ParallelEnv`` (the reference), which of its two agents is controlled and which
is the opponent, the opponent set, and optionally a batched implementation. Observation and
action spaces are read from the ``ParallelEnv`` itself.

Requirements on a user environment (checked by :meth:`EnvironmentSpec.spaces`):

* exactly two agents, the controlled one and the opponent;
* each observation space a 1-D ``Box``; each action space ``Discrete(n)`` or a 1-D
  ``MultiDiscrete`` (components start at 0);
* an episode ends for both when either agent is terminated or truncated.

Anything selecting an environment by name (the trainer's ``--env``, the env node's
``environment`` parameter) accepts a built-in name or ``package.module:attribute``, where the
attribute is an :class:`EnvironmentSpec` or a function returning one. See the package README for
a worked example.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gymnasium import spaces
from pettingzoo import ParallelEnv

from liom_env_node.actions import action_sizes
from liom_env_node.opponents import OpponentMember, OpponentSet
from liom_env_node.trained_policies import TrainedPolicies, load_policy_weights, shipped_weights
from liom_env_node.vector import BatchedEnv, EnvironmentSpaces
from liom_msgs_py.archive import ArchiveError

__all__ = [
    'BUILTIN_ENVIRONMENTS',
    'EUCLIDEAN_VARIANTS',
    'FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS',
    'FORAGING_HELD_OUT_POLICY_WEIGHTS',
    'FORAGING_TRAINED_POLICIES',
    'FORAGING_VARIANTS',
    'MPE_VARIANTS',
    'OPPONENT_SETS',
    'EnvironmentSpec',
    'builtin_environment',
    'load_environment',
]

BUILTIN_ENVIRONMENTS = ('speaker_listener', 'double_speaker_listener', 'level_based_foraging')
"""Names of the paper's three environments."""

EUCLIDEAN_VARIANTS = ('speaker_listener_euclidean', 'double_speaker_listener_euclidean')
"""The particle tasks with the paper's wording of the reward, minus the Euclidean distance (the
built-in ones use its square, as mpe2 and the authors' code do); same opponents."""

MPE_VARIANTS = ('speaker_listener_mpe', 'double_speaker_listener_mpe')
"""The particle tasks with the original multi-agent particle environments' physics step, which
the paper's authors ran (``multiagent``: an action moves the agent in the step it is taken; mpe2
moves it a step later). Same rewards, observations and opponents; returns are higher."""

FORAGING_VARIANTS = ('level_based_foraging_full_sight',)
"""Level-based foraging with the whole field in view, as the environment id of the authors' public
code has it (the paper's text gives sight 4), and observations relative to the observer, as the
paper's text describes them. Same heuristics; the six RL-trained opponents are trained on this
variant (their own weights file)."""

FORAGING_TRAINED_POLICIES = 6
"""RL-trained members of each foraging opponent set (three pairs)."""

OPPONENT_SETS = ('training', 'held_out')
"""The opponent sets an environment may have: the one training draws from, and one that no
training run meets (new speakers' maps, newly trained policies, heuristics with other rules)."""

FORAGING_POLICY_WEIGHTS = 'level_based_foraging_policies.npz'
"""Shipped weights of the six RL-trained foraging opponents (ids 4..9)."""
FORAGING_FULL_SIGHT_POLICY_WEIGHTS = 'level_based_foraging_full_sight_policies.npz'
"""The same for :data:`FORAGING_VARIANTS`' fully observable field."""
FORAGING_HELD_OUT_POLICY_WEIGHTS = 'level_based_foraging_held_out_policies.npz'
"""The held-out set's six RL-trained foraging opponents (ids 2..7): trained like the training set's,
in three pairs, from other seeds."""
FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS = 'level_based_foraging_full_sight_held_out_policies.npz'
"""The same for the fully observable field."""


@dataclass(frozen=True)
class EnvironmentSpec:
    """An environment as training and the env node see it."""

    name: str
    """Identifier used in logs, checkpoints and ROS parameters."""
    make_reference: Callable[[], ParallelEnv[str, Any, Any]]
    """Builds the PettingZoo ``ParallelEnv``; the source of truth for spaces and rules."""
    controlled_agent: str
    """The agent LIOM acts for (agent 1 in the paper)."""
    opponent_agent: str
    """The other agent (agent -1), played by members of ``opponents``."""
    make_opponents: Callable[[], OpponentSet]
    """Builds the opponent set; member ids are what users select."""
    make_batched: Callable[[int, int | None], BatchedEnv] | None = None
    """Optional fast path: ``(copies, seed) -> BatchedEnv`` equal to the reference."""
    description: str = ''
    """One line for listings."""
    opponent_layout: tuple[int, ...] | None = None
    """Columns of the controlled agent's observation that form an observation in the opponent's
    layout, when the two agents are alike (then a policy for either seat can be trained in
    self-play and deployed as an opponent); ``None`` when they are not."""
    make_held_out_opponents: Callable[[], OpponentSet] | None = None
    """Builds a second opponent set that no training run meets (:data:`OPPONENT_SETS`'
    ``held_out``), to test a trained agent against opponents it never saw; ``None``: none."""
    opponent_private: tuple[int, ...] | None = None
    """Columns of the opponent's observation that one-hot encode what only the opponent sees (the
    goal colour in the speaker-listener tasks); analyses label embeddings by it. ``None``: no such
    part."""

    def opponents(self, opponent_set: str = 'training') -> OpponentSet:
        """Build the opponent set named ``opponent_set``, one of :data:`OPPONENT_SETS`.

        Raises:
            ValueError: The name is not a set, or this environment has no held-out set.
        """
        if opponent_set == 'training':
            return self.make_opponents()
        if opponent_set != 'held_out':
            msg = f'unknown opponent set {opponent_set!r}: opponent sets are {", ".join(OPPONENT_SETS)}'
            raise ValueError(msg)
        if self.make_held_out_opponents is None:
            msg = f'environment {self.name!r} has no held-out opponent set'
            raise ValueError(msg)
        return self.make_held_out_opponents()

    def spaces(self) -> EnvironmentSpaces:
        """Read and check the two agents' spaces from a fresh reference environment.

        Raises:
            ValueError: The environment does not have the two named agents, or a space is of a
                kind the learner cannot use.
        """
        env = self.make_reference()
        try:
            agents = list(env.possible_agents)
            if sorted(agents) != sorted([self.controlled_agent, self.opponent_agent]):
                msg = (
                    f'environment {self.name!r} has agents {agents}; it must have exactly the controlled '
                    f'agent {self.controlled_agent!r} and the opponent {self.opponent_agent!r}'
                )
                raise ValueError(msg)
            return EnvironmentSpaces(
                controlled_observation_dim=_observation_dim(
                    env.observation_space(self.controlled_agent), self.controlled_agent
                ),
                opponent_observation_dim=_observation_dim(
                    env.observation_space(self.opponent_agent), self.opponent_agent
                ),
                controlled_action_sizes=action_sizes(
                    env.action_space(self.controlled_agent), self.controlled_agent
                ),
                opponent_action_sizes=action_sizes(
                    env.action_space(self.opponent_agent), self.opponent_agent
                ),
            )
        finally:
            env.close()  # type: ignore[no-untyped-call]  # PettingZoo leaves close() unannotated


def _observation_dim(space: spaces.Space[Any], agent: str) -> int:
    """Return the length of a 1-D Box observation space."""
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        return int(space.shape[0])
    msg = f'{agent}: observation space {space} is not supported; use a 1-D Box'
    raise ValueError(msg)


def _speaker_listener(cost: str = 'squared', integration: str = 'mpe2') -> EnvironmentSpec:
    from liom_env_node.message_maps import HELD_OUT_MESSAGE_MAPS, speaker_listener_opponents
    from liom_env_node.speaker_listener import SpeakerListener
    from liom_env_node.speaker_listener_batched import BatchedSpeakerListener

    return EnvironmentSpec(
        name='speaker_listener' + _variant_suffix(cost, integration),
        make_reference=functools.partial(SpeakerListener, cost=cost, integration=integration),
        controlled_agent=SpeakerListener.controlled_agent,
        opponent_agent=SpeakerListener.opponent_agent,
        make_opponents=lambda: OpponentSet(speaker_listener_opponents()),
        make_held_out_opponents=lambda: OpponentSet(speaker_listener_opponents(HELD_OUT_MESSAGE_MAPS)),
        make_batched=functools.partial(BatchedSpeakerListener, cost=cost, integration=integration),
        description=(
            f'we are the listener; ten speakers with fixed colour->message maps; {cost} distance'
            f'{_physics_note(integration)}'
        ),
        opponent_private=(0, 1, 2),  # the speaker sees the goal's colour one-hot
    )


def _variant_suffix(cost: str, integration: str) -> str:
    return ('' if cost == 'squared' else '_' + cost) + ('' if integration == 'mpe2' else '_' + integration)


def _physics_note(integration: str) -> str:
    return '' if integration == 'mpe2' else "; the original MPE's physics step"


def _double_speaker_listener(cost: str = 'squared', integration: str = 'mpe2') -> EnvironmentSpec:
    from liom_env_node.double_speaker_listener import DoubleSpeakerListener
    from liom_env_node.double_speaker_listener_batched import BatchedDoubleSpeakerListener
    from liom_env_node.message_maps import double_speaker_listener_opponents

    return EnvironmentSpec(
        name='double_speaker_listener' + _variant_suffix(cost, integration),
        make_reference=functools.partial(DoubleSpeakerListener, cost=cost, integration=integration),
        controlled_agent=DoubleSpeakerListener.controlled_agent,
        opponent_agent=DoubleSpeakerListener.opponent_agent,
        make_opponents=lambda: OpponentSet(double_speaker_listener_opponents()),
        make_held_out_opponents=lambda: OpponentSet(
            double_speaker_listener_opponents(opponent_set='held_out')
        ),
        make_batched=functools.partial(BatchedDoubleSpeakerListener, cost=cost, integration=integration),
        description=(
            'both speak and listen; ten fixed message maps, navigation trained in five pairs; '
            f'{cost} distance{_physics_note(integration)}'
        ),
        # agent_0's observation without the other agent's offset (indices 8, 9) is agent_1's.
        opponent_layout=(*range(8), *range(10, 18)),
        # agent_1 sees the colour of agent_0's goal after its velocity and the landmark offsets.
        opponent_private=(8, 9, 10),
    )


def _level_based_foraging(full_sight: bool = False) -> EnvironmentSpec:
    from liom_env_node.foraging import ACTIONS, FULL_SIGHT, OBSERVATION_DIM, SIGHT, LevelBasedForaging
    from liom_env_node.foraging_batched import BatchedLevelBasedForaging
    from liom_env_node.foraging_heuristics import heuristic_opponents, heuristic_rules

    sight = FULL_SIGHT if full_sight else SIGHT

    def opponents(opponent_set: str = 'training') -> OpponentSet:
        # Training: H1-H4 and six trained policies; held out: H5, H6 and six others.
        heuristics = heuristic_opponents(full_sight, heuristic_rules(opponent_set))
        if opponent_set == 'held_out':
            weights_file = (
                FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS
                if full_sight
                else FORAGING_HELD_OUT_POLICY_WEIGHTS
            )
        else:
            weights_file = FORAGING_FULL_SIGHT_POLICY_WEIGHTS if full_sight else FORAGING_POLICY_WEIGHTS
        weights = load_policy_weights(shipped_weights(weights_file), OBSERVATION_DIM, (ACTIONS,))
        trained = FORAGING_TRAINED_POLICIES
        if weights.members != trained:
            msg = f'{weights_file}: {weights.members} policies, expected {trained}'
            raise ArchiveError(msg)
        family = TrainedPolicies(weights)
        learned = tuple(
            OpponentMember(
                id=len(heuristics) + k,
                name=weights.names[k],
                description=f'A2C-trained stochastic policy, pair {k // 2} (seed in the file provenance)',
                policy=family.member(k),
            )
            for k in range(trained)
        )
        return OpponentSet(heuristics + learned)

    return EnvironmentSpec(
        name='level_based_foraging' + ('_full_sight' if full_sight else ''),
        make_reference=functools.partial(LevelBasedForaging, sight=sight, relative=full_sight),
        controlled_agent=LevelBasedForaging.controlled_agent,
        opponent_agent=LevelBasedForaging.opponent_agent,
        make_opponents=opponents,
        make_held_out_opponents=functools.partial(opponents, 'held_out'),
        make_batched=functools.partial(BatchedLevelBasedForaging, sight=sight, relative=full_sight),
        description=(
            f'20x20 grid, 2 agents, 4 foods, {"full sight, relative" if full_sight else "sight 4"}; '
            'heuristics H1-H4 and six RL policies'
        ),
        opponent_layout=tuple(range(18)),  # each agent sees itself first: the layouts are the same
    )


_BUILDERS: dict[str, Callable[[], EnvironmentSpec]] = {
    'speaker_listener': _speaker_listener,
    'double_speaker_listener': _double_speaker_listener,
    'level_based_foraging': _level_based_foraging,
    'speaker_listener_euclidean': functools.partial(_speaker_listener, 'euclidean'),
    'double_speaker_listener_euclidean': functools.partial(_double_speaker_listener, 'euclidean'),
    'speaker_listener_mpe': functools.partial(_speaker_listener, 'squared', 'mpe'),
    'double_speaker_listener_mpe': functools.partial(_double_speaker_listener, 'squared', 'mpe'),
    'level_based_foraging_full_sight': functools.partial(_level_based_foraging, full_sight=True),
}


def builtin_environment(name: str) -> EnvironmentSpec:
    """Return the spec of one of the paper's environments or of one of their variants.

    Raises:
        ValueError: ``name`` is not a built-in environment.
    """
    try:
        return _BUILDERS[name]()
    except KeyError:
        names = ', '.join((*BUILTIN_ENVIRONMENTS, *EUCLIDEAN_VARIANTS, *MPE_VARIANTS, *FORAGING_VARIANTS))
        msg = f'unknown environment {name!r}: built-in environments are {names}'
        raise ValueError(msg) from None


def load_environment(name: str) -> EnvironmentSpec:
    """Resolve a built-in name or a ``package.module:attribute`` reference to an environment spec.

    Raises:
        ValueError: The name is neither, the module or attribute cannot be found, or the attribute
            is not an :class:`EnvironmentSpec` (or a function returning one).
    """
    if ':' not in name:
        return builtin_environment(name)
    module_name, _, attribute = name.partition(':')
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        msg = f'environment {name!r}: cannot import module {module_name!r}: {error}'
        raise ValueError(msg) from error
    try:
        target = getattr(module, attribute)
    except AttributeError:
        msg = f'environment {name!r}: module {module_name!r} has no attribute {attribute!r}'
        raise ValueError(msg) from None
    spec = target() if callable(target) and not isinstance(target, EnvironmentSpec) else target
    if not isinstance(spec, EnvironmentSpec):
        msg = f'environment {name!r}: expected an EnvironmentSpec, got {type(spec).__name__}'
        raise ValueError(msg)
    return spec
