"""The one graph probe of the harnesses, the benchmarks and the tests: a hidden rclpy node of the
calling process on a context of its own, spun by the caller, that counts samples by their header
stamps, records events and ``/diagnostics`` statuses with their arrival time, and waits on what it
counted -- so a harness acts when a run has got this far, whatever the load, never after a guessed
time.

Samples are named by their header stamps (ns): the answers a node re-publishes for the lock-step
handshake's repeats of sample 0 count once.
"""

from __future__ import annotations

import contextlib
import json
import struct
import time
import uuid
from collections.abc import Callable
from typing import Any


def stamp_ns(raw: bytes) -> int:
    """Header stamp (ns) of a little-endian CDR message that starts with a std_msgs/Header
    (Imu, JointState: CDR header, then sec int32 and nanosec uint32)."""
    if raw[:2] != b"\x00\x01":
        raise ValueError("not a little-endian CDR message")
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


class GraphProbe:
    """A hidden node ``_pcatmd_<name>_<hex>`` (a leading underscore: the namespace guard and
    ``ros2 node list`` skip it) with its own context and SingleThreadedExecutor. Subscribe with
    :meth:`track_stamps` (or :meth:`counting` for one topic), :meth:`record_events`,
    :meth:`record_diagnostics`, :meth:`on_raw`; spin with :meth:`spin_until`; :meth:`close` it
    (or use it as a context manager). Signals are left to the caller (StopSignals)."""

    def __init__(self, name: str = "probe") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"_pcatmd_{name}_{uuid.uuid4().hex[:6]}", context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        #: (monotonic arrival, event payload) of every recorded event.
        self.events: list[tuple[float, dict]] = []
        #: (monotonic arrival, status name, level, message, values) of every recorded status.
        self.diags: list[tuple[float, str, int, str, dict[str, str]]] = []
        self._stamps: dict[str, list[int]] = {}
        self._first: str | None = None

    @classmethod
    def counting(cls, topic: str, msg_type: Any = None, name: str = "probe") -> GraphProbe:
        """A probe counting the samples on ``topic`` (:meth:`track_stamps`; :attr:`count`,
        :meth:`wait_for`)."""
        probe = cls(name)
        probe.track_stamps(topic, msg_type)
        return probe

    # --- subscriptions ------------------------------------------------------------------------
    def on_raw(self, topic: str, msg_type: Any, callback: Callable[[bytes], None], qos: Any = None) -> None:
        """Subscribe ``callback`` to the serialised messages on ``topic`` (default QoS: the
        loop's, reliable keep-last 1000)."""
        from pcatmd_control.nodes.qos import data_qos

        self.node.create_subscription(msg_type, topic, callback, qos or data_qos(), raw=True)

    def track_stamps(self, topic: str, msg_type: Any = None, qos: Any = None,
                     newer_only: bool = True) -> list[int]:
        """Record the header stamps (ns) of the samples on ``topic`` (default JointState) in the
        order they come: with ``newer_only`` each once and only newer than the last (a repeat or
        an old sample is not a new one), else every message's; returns the live list. A message
        without a header counts as a sample of its own."""
        if msg_type is None:
            from sensor_msgs.msg import JointState

            msg_type = JointState
        seen = self._stamps.setdefault(topic, [])
        self._first = self._first or topic

        def on(raw: bytes) -> None:
            try:
                ns = stamp_ns(raw)
            except (ValueError, struct.error):
                seen.append(seen[-1] + 1 if seen else 0)
                return
            if not newer_only or not seen or ns > seen[-1]:
                seen.append(ns)

        self.on_raw(topic, msg_type, on, qos)
        return seen

    def stamps(self, topic: str) -> list[int]:
        """The stamps :meth:`track_stamps` recorded on ``topic``."""
        return self._stamps[topic]

    @property
    def count(self) -> int:
        """Samples seen so far on the first tracked topic."""
        return len(self._stamps[self._first]) if self._first else 0

    def record_events(self, namespace: str) -> None:
        """Record the run's events (``<namespace>/experiment/events``, pcatmd_msgs_json) in :attr:`events`."""
        from std_msgs.msg import String

        def on(msg: Any) -> None:
            with contextlib.suppress(ValueError):
                self.events.append((time.monotonic(), json.loads(msg.data)))

        self.node.create_subscription(String, f"{namespace}/experiment/events", on, 100)

    def record_diagnostics(self, namespace: str = "") -> None:
        """Record every ``/diagnostics`` status (of the nodes under ``namespace``: ``''`` = all)
        in :attr:`diags`."""
        from diagnostic_msgs.msg import DiagnosticArray

        def on(msg: Any) -> None:
            now = time.monotonic()
            for st in msg.status:
                if namespace and namespace + "/" not in st.name:
                    continue
                level = st.level if isinstance(st.level, int) else ord(st.level)
                self.diags.append((now, st.name, level, st.message, {kv.key: kv.value for kv in st.values}))

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on, 100)

    # --- what was recorded --------------------------------------------------------------------
    def event_after(self, t: float, name: str) -> float | None:
        """Arrival time of the first event ``name`` after ``t`` (monotonic s)."""
        return next((w for w, e in self.events if w >= t and e.get("event") == name), None)

    def diag_after(self, t: float, node: str, min_level: int = 1, text: str = "") -> float | None:
        """Arrival time of the first status of ``node`` (executable name) at ``min_level`` or
        worse (1 = WARN) after ``t`` whose message contains ``text``."""
        suffix = f"/{node}"
        return next((w for w, name, lvl, msg, _ in self.diags if w >= t and name.endswith(suffix)
                     and lvl >= min_level and text in msg), None)

    def diag_value(self, node: str, key: str) -> str | None:
        """The latest value of ``key`` reported by ``node`` (executable name; ``''``: any node)."""
        for _w, name, _lvl, _msg, values in reversed(self.diags):
            if (not node or name.endswith(f"/{node}")) and key in values:
                return values[key]
        return None

    # --- spinning -----------------------------------------------------------------------------
    def spin_until(self, done: Callable[[], bool], timeout_s: float, stop: Any = None,
                   alive: Callable[[], bool] | None = None, what: str = "run") -> bool:
        """Spin until ``done()`` (True), ``timeout_s`` passed or ``alive()`` is false (then
        ``done()``); ``stop``: a StopSignals looked at every spin (its interruption names ``what``)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if stop is not None:
                stop.check(what)
            if done():
                return True
            if alive is not None and not alive():
                break
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def spin_for(self, seconds: float, stop: Any = None) -> None:
        """Spin for ``seconds`` (taking what comes meanwhile; never a synchronisation)."""
        self.spin_until(lambda: False, seconds, stop)

    def wait_for(self, n: int, timeout_s: float, alive: Callable[[], bool] | None = None,
                 stop: Any = None) -> bool:
        """Spin until :attr:`count` reaches ``n`` (True), ``timeout_s`` passed or ``alive()`` is
        false (False)."""
        return self.spin_until(lambda: self.count >= n, timeout_s, stop, alive)

    def now_ns(self) -> int:
        """This node's clock (ns): ROS time, the plant's time base in real time."""
        return self.node.get_clock().now().nanoseconds

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> GraphProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
