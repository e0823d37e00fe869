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

    @property
    def has_opponent_model(self) -> bool:
        """Whether the method trains an encoder and a decoder."""
        return self.local_inputs is not None or self.privileged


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
