"""Tests of liom_env_node.answer_wait: when a tick is given up and when the next one may go."""

from __future__ import annotations

import pytest

from liom_env_node.answer_wait import AnswerWait


def _answering(timeout_s: float = 1.0) -> AnswerWait:
    """A wait whose agent has answered one tick, with the next tick sent at t = 10."""
    wait = AnswerWait(timeout_s)
    wait.sent(0.0)
    wait.answered()
    wait.sent(10.0)
    return wait


def test_an_agent_is_waited_for_without_limit_until_its_first_answer():
    wait = AnswerWait(1.0)
    wait.sent(0.0)
    assert not wait.proven
    assert wait.give_up(1e6, agents=1, readers=1) is None
    wait.answered()
    assert wait.proven


def test_a_tick_is_given_up_after_the_timeout_once_the_agent_has_answered():
    wait = _answering(timeout_s=2.0)
    assert wait.give_up(11.9, agents=1, readers=1) is None
    assert wait.give_up(12.1, agents=1, readers=1) == 'timeout'
    assert not wait.proven  # the next tick waits for a first answer again


def test_an_agent_that_leaves_the_graph_loses_its_tick_at_once():
    wait = AnswerWait(1.0)
    wait.sent(0.0)
    assert wait.give_up(0.0, agents=0, readers=0) == 'agent lost'


def test_after_a_fault_the_next_tick_waits_until_the_agent_is_heard_from():
    wait = _answering()
    assert wait.give_up(20.0, agents=1, readers=2) == 'timeout'
    assert wait.holding
    assert not wait.may_send(agents=1, readers=2)
    wait.heard()  # a late answer to the abandoned tick: the agent lives
    assert wait.may_send(agents=1, readers=2)
    assert not wait.holding


@pytest.mark.parametrize(
    'counts',
    [
        # (agent/action publishers, agent/observation readers); a recorder reads too.
        [(1, 2), (2, 3)],  # a new agent starts while the killed one is still listed
        [(1, 2), (0, 1), (1, 2)],  # the killed agent's lease runs out, then a new agent starts
        [(1, 2), (2, 2), (2, 3)],  # the new agent's reader is matched after its writer
    ],
)
def test_after_a_fault_a_new_agent_matched_on_both_topics_releases_the_next_tick(counts):
    wait = _answering()
    assert wait.give_up(20.0, *counts[0]) == 'timeout'
    released = [wait.may_send(*pair) for pair in counts]
    assert released == [False] * (len(counts) - 1) + [True]


def test_a_new_publisher_alone_does_not_release_a_held_tick():
    wait = _answering()
    assert wait.give_up(20.0, agents=1, readers=2) == 'timeout'
    assert not wait.may_send(agents=2, readers=2)  # its tick would reach the old reader only


def test_without_a_fault_the_next_tick_may_always_go():
    wait = _answering()
    assert wait.may_send(agents=1, readers=2)
    assert wait.may_send(agents=0, readers=0)  # the env node's graph check is what holds it then


@pytest.mark.parametrize('timeout_s', [0.0, -1.0])
def test_the_timeout_must_be_positive(timeout_s):
    with pytest.raises(ValueError, match='answer timeout must be > 0'):
        AnswerWait(timeout_s)
