"""Telling a restarted env node from its messages: each carries the id of the node that sent it.

The env node puts its ``env_id`` (the one its ``ArenaSpec`` announces, new in every process) in
the ``header.frame_id`` of every data message it publishes (none of them is spatial, so the field
is free). A node started again after a crash has a new id, so a reader sees the new incarnation
at its first message, in order with the data itself, where a graph event (a publisher appearing)
is neither: a killed node stays on the graph until its DDS lease runs out.
"""

from __future__ import annotations

__all__ = ['Incarnations']


class Incarnations:
    """Follows the id of the node publishing a stream (or several streams of one node)."""

    def __init__(self) -> None:
        """No message seen yet."""
        self.incarnation = 0
        """New ids seen after the first one."""
        self._current: str | None = None
        self._earlier: set[str] = set()

    def observe(self, source: str) -> bool:
        """Account for a message from ``source``; return whether it is the first of a new incarnation.

        An empty ``source`` (a publisher that does not say) never is, nor is a late message of
        an incarnation seen before.
        """
        if not source or source == self._current or source in self._earlier:
            return False
        if self._current is None:
            self._current = source
            return False
        self._earlier.add(self._current)
        self._current = source
        self.incarnation += 1
        return True
