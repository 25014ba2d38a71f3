"""What every pcatmd node shares: parameters, QoS, stamps, /diagnostics and the Jazzy-safe main.

Nodes are thin: each wraps one pure object (IirFilter, PhaseControlLaw, VelocityPredictor,
ShakingTablePlant) and this module holds the ROS plumbing they have in common.

Parameters: every node is created with ``automatically_declare_parameters_from_overrides``, so
the ``/**`` entry of ``config/paper_specimen.yaml`` (``--params-file``) declares the whole
``specimen.*`` tree and ``gains.*`` on every node. A node started without a params file declares
the same tree from the repo's default config, so it never runs on a half-declared specimen.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from pcatmd_control.errors import PcatmdError
from pcatmd_control.specimen import (
    Specimen,
    default_config_path,
    read_parameter_file,
    specimen_from_parameters,
)

DEFAULT_NAMESPACE = "/pcatmd"
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def data_qos(depth: int = 1000) -> QoSProfile:
    """Reliable, keep-last. Lock-step has one sample in flight, but a recorder may fall behind for
    a moment: the deep history keeps a reliable writer from overwriting what it has not taken."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth)


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def sample_ns(k: int, dt: float) -> int:
    """Stamp of sample k (ns): ``k·Δt`` rounded once, so every node computes the same integer."""
    return round(k * dt * 1e9)


class PcatmdNode(Node):
    """Base of the pcatmd nodes: parameter helpers, topic names, health on /diagnostics."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        kwargs.setdefault("automatically_declare_parameters_from_overrides", True)
        super().__init__(name, **kwargs)
        self.finished = False  # set by a node that ends by itself (the plant, at the record's end)
        self.exit_code = 0
        self.param("namespace", DEFAULT_NAMESPACE)
        ns = str(self.get_parameter("namespace").value).rstrip("/")
        self.topic_ns = ns if ns.startswith("/") else "/" + ns
        self._ensure_specimen_parameters()
        self.health: dict[str, Any] = {}
        self.level = OK
        self.message = "ok"
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

    # --- parameters -----------------------------------------------------------------------
    def param(self, name: str, default: Any) -> Any:
        """Declare ``name`` with ``default`` unless the params file already declared it."""
        if not self.has_parameter(name):
            self.declare_parameter(name, default)
        return self.get_parameter(name).value

    def _ensure_specimen_parameters(self) -> None:
        if any(n.startswith("specimen.") for n in self._parameters):
            return
        flat = read_parameter_file(default_config_path())
        for key, value in flat.items():
            if key.startswith("specimen.") or key.startswith("gains."):
                self.param(key, value)

    def flat_parameters(self, prefixes: Iterable[str] = ("specimen.", "gains.")) -> dict[str, Any]:
        pre = tuple(prefixes)
        return {n: p.value for n, p in self._parameters.items() if n.startswith(pre)}

    def specimen(self, overrides: dict[str, Any] | None = None) -> Specimen:
        flat = self.flat_parameters()
        flat.update(overrides or {})
        return specimen_from_parameters(flat)

    def topic(self, name: str) -> str:
        return f"{self.topic_ns}/{name}"

    # --- health ---------------------------------------------------------------------------
    def set_status(self, level: int, message: str) -> None:
        """Change the node's state; a change is published at once (not only on the 1 Hz beat)."""
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        if changed:
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.level = self.level
        st.name = f"pcatmd: {self.get_fully_qualified_name()}"
        st.hardware_id = "pcatmd"
        st.message = self.message
        st.values = [KeyValue(key=str(k), value=_text(v)) for k, v in self.health.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)


def _text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, dict | list):
        return json.dumps(v)
    return str(v)


def parameter_value(p: Parameter) -> Any:
    return p.value


def spin_node(factory: Callable[[], PcatmdNode], args: list[str] | None = None) -> int:
    """Jazzy-safe main: ``rclpy.init`` returns None (no context manager); spin until Ctrl-C,
    SIGTERM, or the node says it is finished; always destroy and ``try_shutdown``."""
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
        return int(node.exit_code)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except PcatmdError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
