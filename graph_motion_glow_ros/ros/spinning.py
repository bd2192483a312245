"""How every node's ``main`` starts and stops: spinning until Ctrl-C or an external shutdown, one
node served until then, and SIGINT / SIGTERM as a stop event for the tools that end on their own.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

NodeType = TypeVar("NodeType", bound=Node)


@contextmanager
def until_shutdown(executor: Executor) -> Iterator[None]:
    """Ends the block quietly on Ctrl-C or a shutdown of the executor's context.

    A shutdown (e.g. rclpy's SIGINT handler) that lands while the executor builds its wait set
    raises an ``RCLError`` about an invalid context instead of ``ExternalShutdownException``: once
    the context is down, that is the same clean stop. Any other error propagates.
    """
    try:
        yield
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except rclpy_implementation.RCLError:
        if rclpy.ok(context=executor.context):
            raise


def spin_until_shutdown(executor: Executor) -> None:
    """Spin until Ctrl-C or a shutdown of the context (see :func:`until_shutdown`)."""
    with until_shutdown(executor):
        executor.spin()


def serve(
    name: str,
    make_node: Callable[[], NodeType],
    errors: tuple[type[Exception], ...],
    close: Callable[[NodeType], None],
) -> int:
    """The node of an initialised rclpy, spun until Ctrl-C or a shutdown; the exit status.

    An error of ``errors`` while ``make_node()`` builds it is one line ``<name>: error: ...`` and
    exit status 1. At the end ``close(node)``, then the executor, the node and rclpy are shut down.
    """
    try:
        node = make_node()
    except errors as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        spin_until_shutdown(executor)
    finally:
        close(node)
        executor.shutdown(timeout_sec=1.0)  # its guard conditions go before the node and context
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def init_with_stop_event(argv: list[str]) -> threading.Event:
    """rclpy initialised without its signal handlers: SIGINT and SIGTERM set the returned event,
    which the tool polls to stop cleanly (replay, record)."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    return stop
