"""The learners as configuration: what the opponent model's encoder reads, if there is one.

One learner code path runs all of them (:mod:`liom_trainer.learner`); a method only decides the
encoder's per-step input.
"""

from __future__ import annotations

from dataclasses import dataclass

from liom_agent_node.local_inputs import LocalInputs

__all__ = ['METHODS', 'Method', 'method']


@dataclass(frozen=True)
class Method:
    """One of the paper's learners."""

    name: str
    """Identifier used on the command line, in run directories and in checkpoints."""
    description: str
    """One line for listings and plots."""
    local_inputs: LocalInputs | None = None
    """LIOM family: the controlled agent's local history the encoder reads."""
    privileged: bool = False
    """FIOM: the encoder reads the opponent's observation and previous action instead."""
    sees_opponent_id: bool = False
    """The policy reads the opponent's id (one-hot) beside its observation: a reference for
    analyses, the most any model of the opponent could tell it; privileged at execution."""

    @property
    def has_opponent_model(self) -> bool:
        """Whether the method trains an encoder and a decoder."""
        return self.local_inputs is not None or self.privileged

    @property
    def executable(self) -> bool:
        """Whether the agent node can run it: it reads the controlled agent's own topics only."""
        return not (self.privileged or self.sees_opponent_id)


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method('liom', 'LIOM: encoder on own observation, previous action and reward', LocalInputs()),
        Method(
            'fiom',
            "FIOM: encoder on the opponent's observation and previous action (privileged at execution)",
            privileged=True,
        ),
        Method('nom', 'NOM: A2C without an opponent model'),
        Method(
            'nom_id',
            "NOM told the opponent's id: A2C on o1 and the id one-hot, no opponent model (a reference)",
            sees_opponent_id=True,
        ),
        Method('liom_obs_act', 'LIOM ablation: observation and action', LocalInputs(reward=False)),
        Method('liom_obs_rew', 'LIOM ablation: observation and reward', LocalInputs(action=False)),
        Method('liom_act_rew', 'LIOM ablation: action and reward', LocalInputs(observation=False)),
    )
}
"""Every method, by name."""


def method(name: str) -> Method:
    """Look a method up by name.

    Raises:
        ValueError: ``name`` is not a method.
    """
    try:
        return METHODS[name]
    except KeyError:
        msg = f'unknown method {name!r}: methods are {", ".join(METHODS)}'
        raise ValueError(msg) from None
