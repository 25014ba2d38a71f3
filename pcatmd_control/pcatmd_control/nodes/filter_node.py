"""filter_node: the accelerometer's IIR band-pass filter (Eqs. 6-7) as a ROS 2 node.

Subscribes ``<ns>/floor<j>/acceleration`` (sensor_msgs/Imu, ``linear_acceleration.x`` in m/s²),
publishes ``<ns>/floor<j>/acceleration/filtered`` with the same header (the stamp names the
sample). The filter is :class:`pcatmd_control.iir_filter.IirFilter` built from the parameter
``specimen.filter.sos``. A NaN/inf sample is rejected and counted: it never enters the filter's
registers (one bad sample would poison every later output of an IIR filter). A sample whose
stamp was already filtered (a lock-step retransmission) is answered from the cache, so the
registers advance exactly once per sample.
"""

from __future__ import annotations

import math
import struct
import sys

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from pcatmd_control.iir_filter import IirFilter
from pcatmd_control.nodes.common import OK, WARN, PcatmdNode, data_qos, spin_node
from pcatmd_control.nodes.imu_cdr import ImuWriter, frame_id_of, read_imu


class FilterNode(PcatmdNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("filter_node", **kwargs)
        spec = self.specimen()
        self.filter = IirFilter(spec.filter.sos)
        floor = spec.atmd.floor
        self.health = {"samples": 0, "rejected_samples": 0, "retransmissions": 0}
        self._last_ns = -1
        self._last_out: bytes | None = None
        self._writer = ImuWriter()
        self.pub = self.create_publisher(Imu, self.topic(f"floor{floor}/acceleration/filtered"), data_qos())
        # raw=True: the CDR bytes are read and written directly (imu_cdr: rclpy's Imu <-> Python
        # conversion was the largest per-sample cost of this node).
        self.sub = self.create_subscription(Imu, self.topic(f"floor{floor}/acceleration"), self._on_raw,
                                            data_qos(), raw=True)
        self.create_timer(1.0, self.publish_diagnostics)

    def _on_raw(self, raw: bytes) -> None:
        try:
            sec, nsec, x = read_imu(raw)
            frame = frame_id_of(raw)
        except (ValueError, struct.error):  # not little-endian CDR: let rclpy convert it
            msg = deserialize_message(raw, Imu)
            sec, nsec, x = msg.header.stamp.sec, msg.header.stamp.nanosec, msg.linear_acceleration.x
            frame = msg.header.frame_id.encode()
        self._on_sample(sec, nsec, frame, x)

    def _on_sample(self, sec: int, nsec: int, frame: bytes, x: float) -> None:
        ns = sec * 1_000_000_000 + nsec
        if ns <= self._last_ns:
            if ns == self._last_ns and self._last_out is not None:
                self.health["retransmissions"] += 1
                self.pub.publish(self._last_out)
            return
        if not self.readers_ready(self.pub):
            return  # the plant re-sends this sample (handshake); registers untouched
        if not math.isfinite(x):
            self.health["rejected_samples"] += 1
            self.set_status(WARN, f"rejected non-finite sample at t={ns * 1e-9:.3f} s")
            return
        self._writer.set_frame_id(frame)
        out = self._writer.bytes(sec, nsec, self.filter.step(x))  # same header as the sample
        self._last_ns, self._last_out = ns, out
        self.health["samples"] += 1
        self.pub.publish(out)
        if self.level != OK and self.health["samples"] % 200 == 0:
            self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(FilterNode, args)


if __name__ == "__main__":
    sys.exit(main())
