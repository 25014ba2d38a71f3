"""A relay node started with ``min_subscribers`` holds back its first answer until its output is
matched with that many readers, without touching its registers, so a recorder that matches late
still gets sample 0 (the plant's handshake re-sends it until the loop answers)."""

from __future__ import annotations

import time
import uuid

from helpers.paths import sources_first_on_pythonpath

sources_first_on_pythonpath()

import rclpy  # noqa: E402
from pcatmd_control.filter.iir_filter import IirFilter  # noqa: E402
from pcatmd_control.nodes.base import ns_stamp  # noqa: E402
from pcatmd_control.nodes.qos import data_qos  # noqa: E402
from pcatmd_sim.experiment.launcher import Launcher, NodeSpec  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402


def _spin_until(ex, cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.02)
    return cond()


def test_filter_node_answers_only_once_all_its_readers_are_matched(paper_config, specimen, tmp_path):
    ns = f"/pcatmd_test_{uuid.uuid4().hex[:8]}"
    la = Launcher(paper_config, ns, "modules", tmp_path)
    la.start(NodeSpec("pcatmd_control", "filter_node", {"min_subscribers": 2}))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("pcatmd_test_readers", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        pub = node.create_publisher(Imu, f"{ns}/floor3/acceleration", data_qos())
        first, second = [], []
        node.create_subscription(Imu, f"{ns}/floor3/acceleration/filtered", first.append, data_qos())
        assert _spin_until(ex, lambda: pub.get_subscription_count() > 0, 20.0), "filter never matched"
        sample = Imu()
        sample.header.stamp = ns_stamp(0)
        sample.linear_acceleration.x = 1.5
        # One reader of two: the sample is held back, however often it is sent.
        for _ in range(5):
            pub.publish(sample)
            _spin_until(ex, lambda: bool(first), 0.2)
        assert first == []
        node.create_subscription(Imu, f"{ns}/floor3/acceleration/filtered", second.append, data_qos())
        answered = _spin_until(ex, lambda: (pub.publish(sample), bool(first) and bool(second))[1], 20.0)
        assert answered, "no answer after the second reader matched"
        expected = IirFilter(specimen.filter.sos).step(1.5)  # registers were untouched until now
        assert first[0].linear_acceleration.x == expected
        assert second[0].linear_acceleration.x == expected
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = la.stop_all()
        assert all(c is not None for c in codes.values()), codes
