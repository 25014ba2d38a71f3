"""An rclpy node of the test process on a context of its own (so it never shares rclpy's global
context with another part of the test), spun by an executor the caller ticks: the one graph probe
(:class:`pcatmd_sim.experiment.probe.GraphProbe`) of the harnesses and benchmarks."""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Iterator
from typing import Any

from helpers.wait import wait_until


@contextlib.contextmanager
def probe_node(prefix: str = "test_probe") -> Iterator[tuple[Any, Any]]:
    """``(node, executor)`` of a :class:`~pcatmd_sim.experiment.probe.GraphProbe` named after
    ``prefix``; everything is destroyed and the context shut down after."""
    from pcatmd_sim.experiment.probe import GraphProbe

    with GraphProbe(prefix) as probe:
        yield probe.node, probe.executor


def fresh_namespace(prefix: str = "pcatmd_test") -> str:
    """A namespace no other run uses: ``/<prefix>_<8 random hex digits>``."""
    return f"/{prefix}_{uuid.uuid4().hex[:8]}"


class FilterProbe:
    """A probe node on a run's namespace ``ns``: it publishes ``floor3/acceleration`` (and the
    run's events), takes ``floor3/acceleration/filtered`` (``out``) and the namespace's
    ``/diagnostics`` statuses (``diag``: (monotonic arrival, status)); the caller spins it
    (``spin_until``) and closes it."""

    def __init__(self, ns: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from pcatmd_control.nodes.qos import EVENTS_QOS, data_qos
        from sensor_msgs.msg import Imu
        from std_msgs.msg import String

        self.ns = ns
        self._stack = contextlib.ExitStack()
        self.node, self.ex = self._stack.enter_context(probe_node("probe"))
        self.diag: list[tuple[float, object]] = []  # (monotonic arrival, DiagnosticStatus)
        self.out: list[object] = []
        self.pub = self.node.create_publisher(Imu, f"{ns}/floor3/acceleration", data_qos())
        self.events = self.node.create_publisher(String, f"{ns}/experiment/events", EVENTS_QOS)
        self.sub = self.node.create_subscription(Imu, f"{ns}/floor3/acceleration/filtered", self.out.append,
                                                 data_qos())
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if self.ns + "/" in st.name:
                self.diag.append((time.monotonic(), st))

    def spin_until(self, cond, timeout: float, what: str, proc=None) -> None:
        wait_until(cond, timeout, what, alive=() if proc is None else (proc,),
                   tick=lambda: self.ex.spin_once(timeout_sec=0.01))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=max(0.0, end - time.monotonic()))

    def imu(self, stamp_ns: int, x: float):
        from pcatmd_control.nodes.base import ns_stamp
        from sensor_msgs.msg import Imu

        m = Imu()
        m.header.stamp = ns_stamp(stamp_ns)
        m.linear_acceleration.x = x
        return m

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def last_value(self, key: str) -> str | None:
        for _, st in reversed(self.diag):
            for kv in st.values:
                if kv.key == key:
                    return kv.value
        return None

    def close(self) -> None:
        self._stack.close()
