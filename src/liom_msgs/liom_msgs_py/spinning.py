"""The run loop every LIOM node uses: spin until done or until SIGINT/SIGTERM, then return.

:func:`run_node` is the whole ``main`` of a node: init, construct (a bad parameter exits with code 2
and a message naming it), spin, then destroy the node and shut rclpy down in order.

Every node runs with its BLAS and OpenMP pools capped at one thread. A node's matrix products are
small (one tick of a few copies); a multi-threaded BLAS gains nothing on them, and its worker
threads spin while they wait, taking the cores that the other nodes of the graph need: on two
cores, with env, agent and trainer nodes side by side, the agent's acting step took 4 ms instead
of 0.1 ms and online training ran three times slower (ad hoc runs). A node that wants more
threads for itself (the trainer's ``torch_threads``) sets them after this cap. The ``liom``
command line sets ``OPENBLAS_NUM_THREADS=1`` for itself and its children for the same reason, but
a node may be started without it (``ros2 run``), so the node caps its own pools here.

A node run with ``status_period_s`` > 0 (a parameter every node has; 0, the default, is off)
prints ``LIOM_STATUS <json>`` that often while it runs: the same fields as its summary line at the
end, so a supervisor (``liom launch``) can show a one-line status per node.

rclpy's own signal handler shuts the context down from the handler, so a callback that is
publishing at that moment fails with "publisher's context is invalid". Here the signals only set
a flag, which the loop checks between callbacks.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any, TypeVar

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from threadpoolctl import threadpool_limits

from liom_msgs_py.parameters import declare_number

__all__ = ['STATUS_TAG', 'run_node', 'spin_until_stopped', 'wait_for_acknowledgements']

STATUS_TAG = 'LIOM_STATUS'
"""Prefix of the status lines a node prints while it runs (see ``status_period_s``)."""

NodeT = TypeVar('NodeT', bound=Node)


def wait_for_acknowledgements(publishers: Sequence[Publisher], timeout_s: float) -> list[str]:
    """Wait up to ``timeout_s`` in all until every reader acknowledged every message of ``publishers``.

    A node about to exit calls this: a reliable reader whose side of the match completed late
    receives the writers' history only by repair, which takes up to the DDS heartbeat period, and
    an exiting process takes its history with it. Returns the topics still unacknowledged.
    """
    deadline = time.monotonic() + timeout_s
    unacknowledged = []
    for publisher in publishers:
        remaining = Duration(nanoseconds=max(0, int((deadline - time.monotonic()) * 1e9)))
        if not publisher.wait_for_all_acked(remaining):
            unacknowledged.append(publisher.topic_name)
    return unacknowledged


def spin_until_stopped(node: Node, done: Future | None = None, poll_s: float = 0.05) -> bool:
    """Spin ``node`` until ``done`` completes or SIGINT/SIGTERM arrives.

    Args:
        node: The node to spin; its context must be initialised.
        done: Optional future whose completion ends the loop.
        poll_s: Longest wait for work before the stop flag is checked again.

    Returns:
        True if a signal stopped the loop, False if ``done`` completed.

    """
    stopped = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stopped.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stopped.is_set() and not (done is not None and done.done()):
            executor.spin_once(timeout_sec=poll_s)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stopped.is_set()


def run_node(
    name: str,
    make_node: Callable[[], NodeT],
    args: list[str] | None = None,
    *,
    done: Callable[[NodeT], Future | None] = lambda node: None,
    exit_code: Callable[[NodeT, bool], int] = lambda node, stopped: 0,
    summary: Callable[[NodeT], dict[str, Any]] | None = None,
) -> int:
    """Run a node as a process's ``main`` and return the process exit code.

    Args:
        name: Executable name, used in the bad-configuration message.
        make_node: Builds the node; a ``ValueError`` or rclpy ``ParameterException`` it raises is a
            bad configuration: printed as ``<name>: bad configuration: ...``, exit code 2.
        args: Command-line arguments for rclpy (``--ros-args ...``); default ``sys.argv``.
        done: Returns the future whose completion ends the run, or ``None`` to run until stopped.
            A node that finds out only while running that it is misconfigured (another node's
            announcement shows it does not fit) completes it with a ``ValueError``: printed as a
            bad configuration, exit code 2, and ``exit_code`` is not called.
        exit_code: Called with the node and whether a signal stopped it; returns the exit code.
        summary: What the node has done so far; printed as a ``LIOM_STATUS`` line every
            ``status_period_s`` seconds (a parameter declared here) when that is above 0.

    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: NodeT | None = None
    threadpool_limits(limits=1)
    try:
        try:
            node = make_node()
            if summary is not None:
                _print_status_periodically(node, summary)
        except (ValueError, ParameterException) as exc:
            print(f'{name}: bad configuration: {exc}', flush=True)
            return 2
        future = done(node)
        stopped = spin_until_stopped(node, future)
        error = future.exception() if future is not None and future.done() else None
        if isinstance(error, ValueError):
            print(f'{name}: bad configuration: {error}', flush=True)
            return 2
        return exit_code(node, stopped)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _print_status_periodically(node: NodeT, summary: Callable[[NodeT], dict[str, Any]]) -> None:
    period_s = declare_number(
        node, 'status_period_s', 0.0, f'seconds between {STATUS_TAG} lines on stdout (0: none)'
    )
    if period_s < 0:
        msg = f'parameter status_period_s must be >= 0, got {period_s}'
        raise ValueError(msg)
    if period_s > 0:
        node.create_timer(
            period_s, lambda: print(f'{STATUS_TAG} {json.dumps(summary(node), sort_keys=True)}', flush=True)
        )
