"""A node's health on /diagnostics: levels, the status it publishes, and the reject counter.

What /diagnostics says: one status per node, its level the highest of the node's own state
(:meth:`DiagnosticsNode.set_status`) and its named conditions (:meth:`DiagnosticsNode.set_condition`),
its message that level's text, the figures in values[] (``self.health``). A change of level goes
out at once (a burst allowance bounds a flapping one), anything else with the 1 Hz beat, which
also judges the share of input the node dropped (:meth:`DiagnosticsNode.count_input`).
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE

#: Inputs a beat must have seen before a node judges that it drops most of them.
INPUT_JUDGED_MIN = 10
#: /diagnostics of a node: a beat at most this long (s) after its last message ...
DIAGNOSTICS_BEAT_S = 1.0
#: ... checked this often (s) ...
DIAGNOSTICS_MIN_PERIOD_S = 0.5
#: ... and a change of level at once, up to this many in a burst, one more allowed every
#: DIAGNOSTICS_REFILL_S (s): at most 60 beats + 30 changes + the burst (96) a minute.
DIAGNOSTICS_BURST = 6
DIAGNOSTICS_REFILL_S = 2.0
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def level_of(level: Any) -> int:
    """A DiagnosticStatus level as an int (rclpy gives the byte field as ``bytes``)."""
    return level[0] if isinstance(level, bytes | bytearray) else int(level)


def value_text(v: Any) -> str:
    """A /diagnostics value as text (floats to 6 significant digits, dicts and lists as JSON)."""
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, dict | list):
        return json.dumps(v)
    return str(v)


class RejectCounter:
    """Counts inputs a node does not apply, per reason; once a reason passes
    :attr:`LOG_COUNT` rejections within :attr:`WINDOW_S`, one warning line says why (once per
    reason: a writer that keeps sending the wrong thing is named, the log is not flooded)."""

    LOG_COUNT = 5
    WINDOW_S = 1.0

    def __init__(self, logger: Any, what: str = "input") -> None:
        self.logger = logger
        self.what = what
        self.counts: dict[str, int] = {}
        self.total = 0
        self._window: dict[str, tuple[float, int]] = {}
        self.logged: set[str] = set()

    def reject(self, reason: str, why: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self.total += 1
        if reason in self.logged:
            return
        now = time.monotonic()
        start, n = self._window.get(reason, (now, 0))
        if now - start > self.WINDOW_S:
            start, n = now, 0
        n += 1
        self._window[reason] = (start, n)
        if n >= self.LOG_COUNT:
            self.logged.add(reason)
            self.logger.warning(f"{self.what}s rejected ({reason}, {self.counts[reason]} so far): {why}")


class DiagnosticsNode(Node):
    """A node with a health status on /diagnostics (the base of
    :class:`pcatmd_control.nodes.base.PcatmdNode`).

    :meth:`start_diagnostics` creates the publisher and the beat; ``self.health`` holds the figures
    published as values[] (a node's counters), ``self.level`` / ``self.message`` its own state,
    ``self.conditions`` the named conditions beside it.
    """

    def start_diagnostics(self) -> None:
        """Create the /diagnostics publisher and its beat (steady clock: it ticks whether or not
        sim time moves, so a loop whose plant stopped is still reported)."""
        self.health: dict[str, Any] = {}
        self.level: Any = OK
        self.message = "ok"
        #: Named conditions beside the node's own state (:meth:`set_condition`): key -> (level, text).
        self.conditions: dict[str, tuple[int, str]] = {}
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_last_wall = -math.inf
        self._diag_last_level: int | None = None
        self._diag_tokens = float(DIAGNOSTICS_BURST)
        self._diag_refilled = time.monotonic()
        self._input_window = [0, 0]  # [used, dropped] inputs since the last beat's check
        self._clock_source: DiagnosticsNode | None = None
        self.create_timer(DIAGNOSTICS_MIN_PERIOD_S, self._diagnostics_tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def set_status(self, level: Any, message: str) -> None:
        """The node's own state: ``level`` (OK/WARN/ERROR/STALE) and a text without figures (those
        belong in ``self.health``, published as values[])."""
        self.level, self.message = level, message
        self.publish_diagnostics()

    def set_condition(self, key: str, level: Any, message: str = "") -> None:
        """A named condition beside the node's own state (``stroke_limit``, ``interlock``, ...):
        ``level`` with its ``message``; OK clears it. The highest level of all is published."""
        if level_of(level) == 0:
            self.clear_condition(key)
            return
        self.conditions[key] = (level_of(level), message or key)
        self.publish_diagnostics()

    def clear_condition(self, key: str) -> None:
        """Drop the condition ``key`` (no-op if it is not set)."""
        if self.conditions.pop(key, None) is not None:
            self.publish_diagnostics()

    def status_level(self) -> tuple[int, str]:
        """(level, message) to publish: the highest level wins; on a tie the node's own state."""
        level, message = level_of(self.level), self.message
        for lv, text in self.conditions.values():
            if lv > level:
                level, message = lv, text
        return level, message

    def count_input(self, used: bool) -> None:
        """Count one input message as used or dropped (stale, out of order, rejected): a node that
        drops most of what it receives says so (WARN, ERROR when it used none) at the next beat."""
        self._input_window[0 if used else 1] += 1

    def _check_input_use(self) -> None:
        used, dropped = self._input_window
        self._input_window = [0, 0]
        if used + dropped >= INPUT_JUDGED_MIN and dropped >= used:
            self.health["dropped_input_share"] = round(dropped / (used + dropped), 3)
            level = ERROR if used == 0 else WARN
            self.set_condition("input_dropped", level, "dropping most of its input (see the *_dropped "
                                                      "values)" if used else "dropping all of its input")
        else:  # most input used, or too little to judge (no input at all: STALE says it)
            self.health.pop("dropped_input_share", None)
            self.clear_condition("input_dropped")

    def publish_diagnostics(self, force: bool = False) -> None:
        """Publish the status at once if its level changed (or ``force``), while the burst allowance
        lasts (:data:`DIAGNOSTICS_BURST` messages, one more every :data:`DIAGNOSTICS_REFILL_S`):
        a level that flaps every sample is then carried by the beat instead of flooding the topic.
        Same level: nothing now, the beat carries the new text and values."""
        level, _ = self.status_level()
        if not force and level == self._diag_last_level:
            return
        now = time.monotonic()
        self._diag_tokens = min(DIAGNOSTICS_BURST,
                                self._diag_tokens + (now - self._diag_refilled) / DIAGNOSTICS_REFILL_S)
        self._diag_refilled = now
        if self._diag_tokens >= 1.0:
            self._diag_tokens -= 1.0
            self._send_diagnostics()
        # else: the next beat (at most DIAGNOSTICS_BEAT_S on) carries the new level

    def _diagnostics_tick(self) -> None:
        now = time.monotonic()
        if now - self._diag_last_wall >= DIAGNOSTICS_BEAT_S - 1e-3:
            self._check_input_use()
            self._send_diagnostics()

    def _send_diagnostics(self) -> None:
        level, message = self.status_level()
        st = DiagnosticStatus()
        st.level = bytes([level])
        st.name = f"pcatmd: {self.get_fully_qualified_name()}"
        st.hardware_id = "pcatmd"
        st.message = message
        values = dict(self.health)
        for key, (lv, text) in self.conditions.items():
            values[f"condition.{key}"] = f"{LEVEL_NAMES.get(lv, lv)}: {text}"
        st.values = [KeyValue(key=str(k), value=value_text(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.diagnostics_stamp()
        arr.status = [st]
        self._diag_pub.publish(arr)
        self._diag_last_wall = time.monotonic()
        self._diag_last_level = level

    def diagnostics_stamp(self) -> Time:
        """The node clock: sim time with use_sim_time, else the system clock (or, composed, the
        clock of the node given to :meth:`share_clock_of`)."""
        if self._clock_source is not None:
            return self._clock_source.diagnostics_stamp()
        return self.get_clock().now().to_msg()

    def share_clock_of(self, source: DiagnosticsNode) -> None:
        """Take time from ``source`` in this process instead of from /clock over DDS.

        For nodes composed with the plant in one process (lock-step): the plant *is* the sim
        clock, and a /clock subscription per node would cost a Python callback per node and step
        for nothing. The node's ``use_sim_time`` stays what it was; only the transport changes.
        """
        self._clock_source = source if source is not self else None
        # rclpy's TimeSource holds the /clock subscription (private attribute, stable since Dashing).
        ts = getattr(self, "_time_source", None)
        if ts is not None:
            ts.detach_node()

