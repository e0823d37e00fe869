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
  to the abandoned tick) or a new agent is matched on both topics (one more ``agent/action``
  publisher and one more ``agent/observation`` reader), instead of ticking episodes that are cut
  at their first step. Both, because a tick reaches only the readers matched when it was sent.
"""

from __future__ import annotations

__all__ = ['AnswerWait']


class AnswerWait:
    """The env node's wait for the answers to the tick in flight (times in seconds, any clock)."""

    def __init__(self, timeout_s: float) -> None:
        """Give up on a tick an answering agent leaves unanswered for ``timeout_s`` (> 0)."""
        if not timeout_s > 0:
            msg = f'the answer timeout must be > 0, got {timeout_s!r}'
            raise ValueError(msg)
        self.timeout_s = timeout_s
        self._sent = 0.0
        self._proven = False
        self._floor: tuple[int, int] | None = None

    @property
    def proven(self) -> bool:
        """Whether the agent completed a tick since it appeared or since the last fault."""
        return self._proven

    @property
    def holding(self) -> bool:
        """Whether a fault holds the next tick until the agent is heard from or replaced."""
        return self._floor is not None

    def sent(self, now: float) -> None:
        """A tick went out at ``now``."""
        self._sent = now

    def answered(self) -> None:
        """Every copy of the tick in flight was answered."""
        self._proven = True
        self._floor = None

    def heard(self) -> None:
        """An answer of this arena arrived (maybe to a tick already given up): the agent lives."""
        self._floor = None

    def give_up(self, now: float, agents: int, readers: int) -> str | None:
        """Why the tick in flight is given up now (``'timeout'`` or ``'agent lost'``), or ``None``.

        ``agents`` is the number of ``agent/action`` publishers on the graph, ``readers`` the number
        of ``agent/observation`` readers. Giving up holds the next tick (see :meth:`may_send`).
        """
        if agents == 0:
            reason = 'agent lost'
        elif self._proven and now - self._sent > self.timeout_s:
            reason = 'timeout'
        else:
            return None
        self._proven = False
        self._floor = (agents, readers)
        return reason

    def may_send(self, agents: int, readers: int) -> bool:
        """Whether the next tick may go, given the agents' endpoints on the graph now.

        ``agents`` and ``readers`` count as in :meth:`give_up`.
        """
        if self._floor is None:
            return True
        # A killed agent's endpoints stay listed until its lease runs out; a count dropping and
        # rising again, or rising beside them, is a new agent's.
        floor = (min(self._floor[0], agents), min(self._floor[1], readers))
        if agents > floor[0] and readers > floor[1]:
            self._floor = None
            return True
        self._floor = floor
        return False

    def waited(self, now: float) -> float:
        """Seconds since the tick in flight went out."""
        return now - self._sent
