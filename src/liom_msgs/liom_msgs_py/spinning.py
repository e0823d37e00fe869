"""The run loop every LIOM node uses: spin until done or until SIGINT/SIGTERM, then return.

rclpy's own signal handler shuts the context down from the handler, so a callback that is
publishing at that moment fails with "publisher's context is invalid". Here the signals only set
a flag; the loop notices it between callbacks, and the node's ``main`` destroys the node and shuts
rclpy down in order. Start rclpy with ``signal_handler_options=SignalHandlerOptions.NO``.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

__all__ = ['spin_until_stopped']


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
    executor = SingleThreadedExecutor(context=node.context)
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
