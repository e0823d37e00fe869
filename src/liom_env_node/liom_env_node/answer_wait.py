"""When the env node gives up on a tick's answers, and when it sends the next tick.

Decided by events wherever DDS offers one, so that a slow or busy machine changes how long a
run takes, never what it does:

* An agent that has not yet answered a tick (just started, or back after a fault) is waited for
  without a limit: its first answer may need the reliable protocol's repair, whose delay depends
  on the DDS heartbeat and on the machine, not on the agent.
* An agent that leaves the graph (its ``agent/action`` publisher is gone) loses the tick at once.
* A tick an answering agent leaves unanswered for ``timeout_s`` is given up: a fault path (a hung
  agent, or one killed so hard that DDS still lists it until its lease runs out), counted.
* After giving up, the next tick is held until the agent is heard from again (any answer, even
  to the abandoned tick) or a new agent is on the graph, instead of ticking episodes that are cut
  at their first step. A new agent is one with an ``agent/action`` publisher and an
  ``agent/observation`` reader that the abandoned tick was not sent to: a tick reaches only the
  readers matched when it was sent, so an agent that appeared after it could never answer it.
  Endpoints are told apart by their DDS ids, not counted: a restarted agent may be matched while
  the killed one is still listed, and the killed one may leave the list later (a count that
  included the new agent at the fault would then never rise again).
"""

from __future__ import annotations

__all__ = ['AnswerWait', 'Endpoints']

Endpoints = frozenset[str]
"""Ids of the endpoints on one topic (DDS GIDs, as hex)."""


class AnswerWait:
    """The env node's wait for the answers to the tick in flight (times in seconds, any clock)."""

    def __init__(self, timeout_s: float) -> None:
        """Give up on a tick an answering agent leaves unanswered for ``timeout_s`` (> 0)."""
        if not timeout_s > 0:
            msg = f'the answer timeout must be > 0, got {timeout_s!r}'
            raise ValueError(msg)
        self.timeout_s = timeout_s
        self._sent = 0.0
        self._sent_to: tuple[Endpoints, Endpoints] = (frozenset(), frozenset())
        self._proven = False
        self._floor: tuple[Endpoints, Endpoints] | None = None

    @property
    def proven(self) -> bool:
        """Whether the agent completed a tick since it appeared or since the last fault."""
        return self._proven

    @property
    def holding(self) -> bool:
        """Whether a fault holds the next tick until the agent is heard from or replaced."""
        return self._floor is not None

    def sent(self, now: float, agents: Endpoints, readers: Endpoints) -> None:
        """A tick went out at ``now``, with ``agents`` publishing answers and ``readers`` matched.

        ``agents`` are the ``agent/action`` publishers, ``readers`` the ``agent/observation``
        readers on the graph when it was sent.
        """
        self._sent = now
        self._sent_to = (agents, readers)

    def answered(self) -> None:
        """Every copy of the tick in flight was answered."""
        self._proven = True
        self._floor = None

    def heard(self) -> None:
        """An answer of this arena arrived (maybe to a tick already given up): the agent lives."""
        self._floor = None

    def give_up(self, now: float, agents: int) -> str | None:
        """Why the tick in flight is given up now (``'timeout'`` or ``'agent lost'``), or ``None``.

        ``agents`` is the number of ``agent/action`` publishers on the graph. Giving up holds the
        next tick (see :meth:`may_send`).
        """
        if agents == 0:
            reason = 'agent lost'
        elif self._proven and now - self._sent > self.timeout_s:
            reason = 'timeout'
        else:
            return None
        self._proven = False
        self._floor = self._sent_to
        return reason

    def may_send(self, agents: Endpoints, readers: Endpoints) -> bool:
        """Whether the next tick may go, given the endpoints on the graph now (as in :meth:`sent`)."""
        if self._floor is None:
            return True
        if agents - self._floor[0] and readers - self._floor[1]:
            self._floor = None
            return True
        return False

    def waited(self, now: float) -> float:
        """Seconds since the tick in flight went out."""
        return now - self._sent
