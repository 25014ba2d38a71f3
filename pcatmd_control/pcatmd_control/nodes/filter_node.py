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
import sys

from sensor_msgs.msg import Imu

from pcatmd_control.iir_filter import IirFilter
from pcatmd_control.nodes.common import OK, WARN, PcatmdNode, data_qos, spin_node, stamp_ns


class FilterNode(PcatmdNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("filter_node", **kwargs)
        spec = self.specimen()
        self.filter = IirFilter(spec.filter.sos)
        floor = spec.atmd.floor
        self.health = {"samples": 0, "rejected_samples": 0, "retransmissions": 0}
        self._last_ns = -1
        self._last_out: Imu | None = None
        self._out = Imu()
        self.pub = self.create_publisher(Imu, self.topic(f"floor{floor}/acceleration/filtered"), data_qos())
        self.sub = self.create_subscription(Imu, self.topic(f"floor{floor}/acceleration"), self._on_sample,
                                            data_qos())
        self.create_timer(1.0, self.publish_diagnostics)

    def _on_sample(self, msg: Imu) -> None:
        ns = stamp_ns(msg.header.stamp)
        if ns <= self._last_ns:
            if ns == self._last_ns and self._last_out is not None:
                self.health["retransmissions"] += 1
                self.pub.publish(self._last_out)
            return
        x = msg.linear_acceleration.x
        if not math.isfinite(x):
            self.health["rejected_samples"] += 1
            self.set_status(WARN, f"rejected non-finite sample at t={ns * 1e-9:.3f} s")
            return
        out = self._out  # refilled, not rebuilt: publish() serialises at the call
        out.header.stamp = msg.header.stamp
        out.header.frame_id = msg.header.frame_id
        out.linear_acceleration.x = self.filter.step(x)
        self._last_ns, self._last_out = ns, out
        self.health["samples"] += 1
        self.pub.publish(out)
        if self.level != OK and self.health["samples"] % 200 == 0:
            self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(FilterNode, args)


if __name__ == "__main__":
    sys.exit(main())
