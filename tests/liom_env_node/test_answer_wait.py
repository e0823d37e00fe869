"""Tests of liom_env_node.answer_wait: when a tick is given up and when the next one may go."""

from __future__ import annotations

import pytest

from liom_env_node.answer_wait import AnswerWait

AGENT = frozenset({'agent-1'})
READERS = frozenset({'agent-1 reader', 'recorder reader'})


def _answering(timeout_s: float = 1.0) -> AnswerWait:
    """A wait whose agent has answered one tick, with the next tick sent at t = 10."""
    wait = AnswerWait(timeout_s)
    wait.sent(0.0, AGENT, READERS)
    wait.answered()
    wait.sent(10.0, AGENT, READERS)
    return wait


def test_an_agent_is_waited_for_without_limit_until_its_first_answer():
    wait = AnswerWait(1.0)
    wait.sent(0.0, AGENT, READERS)
    assert not wait.proven
    assert wait.give_up(1e6, agents=1) is None
    wait.answered()
    assert wait.proven


def test_a_tick_is_given_up_after_the_timeout_once_the_agent_has_answered():
    wait = _answering(timeout_s=2.0)
    assert wait.give_up(11.9, agents=1) is None
    assert wait.give_up(12.1, agents=1) == 'timeout'
    assert not wait.proven  # the next tick waits for a first answer again


def test_an_agent_that_leaves_the_graph_loses_its_tick_at_once():
    wait = AnswerWait(1.0)
    wait.sent(0.0, AGENT, READERS)
    assert wait.give_up(0.0, agents=0) == 'agent lost'


def test_after_a_fault_the_next_tick_waits_until_the_agent_is_heard_from():
    wait = _answering()
    assert wait.give_up(20.0, agents=1) == 'timeout'
    assert wait.holding
    assert not wait.may_send(AGENT, READERS)
    wait.heard()  # a late answer to the abandoned tick: the agent lives
    assert wait.may_send(AGENT, READERS)
    assert not wait.holding


NEW = frozenset({'agent-2'})
NEW_READER = frozenset({'agent-2 reader'})
RECORDER = frozenset({'recorder reader'})


@pytest.mark.parametrize(
    'graphs',
    [
        # (agent/action publishers, agent/observation readers) after the fault, one per check.
        [(AGENT | NEW, READERS | NEW_READER)],  # a new agent starts while the killed one is listed
        [(frozenset(), RECORDER), (NEW, RECORDER | NEW_READER)],  # the lease runs out, then a new one
        [(AGENT | NEW, READERS), (AGENT | NEW, READERS | NEW_READER)],  # its reader matched after its writer
        # The killed agent leaves the list after the new one appeared: counts (2, 3) -> (1, 2)
        # look like nothing new, the ids do not.
        [(NEW, RECORDER | NEW_READER)],
    ],
)
def test_after_a_fault_an_agent_the_tick_was_not_sent_to_releases_the_next_tick(graphs):
    wait = _answering()
    assert wait.give_up(20.0, agents=len(graphs[0][0]) or 1) == 'timeout'
    released = [wait.may_send(*graph) for graph in graphs]
    assert released == [False] * (len(graphs) - 1) + [True]


def test_an_agent_that_appeared_before_the_fault_but_after_the_tick_releases_it():
    # A restarted agent matched while the abandoned tick was in flight never got that tick.
    wait = _answering()
    assert wait.give_up(20.0, agents=2) == 'timeout'
    assert wait.may_send(AGENT | NEW, READERS | NEW_READER)


def test_a_new_publisher_alone_does_not_release_a_held_tick():
    wait = _answering()
    assert wait.give_up(20.0, agents=1) == 'timeout'
    assert not wait.may_send(AGENT | NEW, READERS)  # its tick would reach the old reader only
    assert not wait.may_send(AGENT, READERS | NEW_READER)  # a new reader alone (a recorder, say)


def test_without_a_fault_the_next_tick_may_always_go():
    wait = _answering()
    assert wait.may_send(AGENT, READERS)
    assert wait.may_send(frozenset(), frozenset())  # the env node's graph check is what holds it then


@pytest.mark.parametrize('timeout_s', [0.0, -1.0])
def test_the_timeout_must_be_positive(timeout_s):
    with pytest.raises(ValueError, match='answer timeout must be > 0'):
        AnswerWait(timeout_s)
