"""An rclpy node of the test process on a context of its own (so it never shares rclpy's global
context with another part of the test), spun by an executor the caller ticks."""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def probe_node(prefix: str = "test_probe") -> Iterator[tuple[Any, Any]]:
    """``(node, executor)``: a node named ``<prefix>_<random>`` on its own context and a
    SingleThreadedExecutor holding it; everything is destroyed and the context shut down after."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"{prefix}_{uuid.uuid4().hex[:6]}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
