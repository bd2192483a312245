"""Spinning an executor until Ctrl-C or an external shutdown, for every node's ``main``."""

from __future__ import annotations

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation


def spin_until_shutdown(executor: Executor) -> None:
    """Spin until Ctrl-C or a shutdown of the context.

    A shutdown (e.g. rclpy's SIGINT handler) that lands while the executor builds its wait set
    raises an ``RCLError`` about an invalid context instead of ``ExternalShutdownException``: once
    the context is down, that is the same clean stop. Any other error propagates.
    """
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except rclpy_implementation.RCLError:
        if rclpy.ok(context=executor.context):
            raise
