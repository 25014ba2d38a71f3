"""filter_node: the accelerometer's IIR band-pass filter (Eqs. 6-7) as a ROS 2 node.

Subscribes ``floor<j>/acceleration`` (sensor_msgs/Imu, ``linear_acceleration.x`` in m/s²),
publishes ``floor<j>/acceleration/filtered`` with the same header (the stamp names the sample);
both names are relative (``-r __ns:=/lab2`` moves them, ``-r floor3/acceleration:=/imu/data``
remaps the input). The filter is :class:`pcatmd_control.filter.iir_filter.IirFilter` built from the
parameter ``specimen.filter.sos``. A NaN/inf sample is rejected and counted: it never enters the
filter's registers (one bad sample would poison every later output of an IIR filter). A sample
whose stamp was already filtered (a lock-step retransmission) is answered from the cache, so the
registers advance exactly once per sample. One stray sample stamped before the last one (sent late,
reordered) is dropped and counted (``out_of_order_dropped``); two in a row going on from there (a
restarted source, a looped bag: :class:`pcatmd_control.graph.stamps.BackStamps`) reset the filter, are
counted (``time_jumps_back``), logged and said as WARN, and are filtered.
In real time (``clock:=realtime``) a sample older than ``late_tolerance_s`` (0: one period) is
dropped and counted (``stale_samples_dropped``); a node dropping most of its input says WARN (none
used: ERROR); with no input for ``stale_timeout_s`` the node reports STALE on /diagnostics. The
input's reliability is ``sensor_qos`` (``auto``: reliable until a best-effort writer such as an IMU
driver on ``qos_profile_sensor_data`` appears, then best effort, which matches every writer; a writer
the reader cannot match is one warning line).
"""

from __future__ import annotations

import sys

from sensor_msgs.msg import Imu

from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.base import RelayNode
from pcatmd_control.nodes.imu_cdr import ImuWriter, imu_sample
from pcatmd_control.nodes.qos import writer_qos
from pcatmd_control.nodes.relay import Input
from pcatmd_control.nodes.spin import spin_node


class FilterNode(RelayNode):
    PARAMS = (prm.CLOCK, prm.MIN_SUBSCRIBERS, prm.STALE_TIMEOUT, prm.EXIT_ON_RUN_END, prm.ATMD,
              prm.SENSOR_QOS, prm.LATE_TOLERANCE)
    REJECTED_TEXT = "rejected non-finite samples"

    def __init__(self, **kwargs) -> None:
        super().__init__("filter_node", **kwargs)
        spec = self.specimen()
        self.filter = IirFilter(spec.filter.sos)
        floor = spec.atmd.floor
        self.health = {"samples": 0}
        self._writer = ImuWriter()
        topic_in = self.atmd_topic("acceleration", floor)
        self.start_relay(spec.dt, self.create_publisher(Imu, self.atmd_topic("filtered", floor),
                                                        writer_qos(self.p("clock"))))
        # raw=True: the CDR bytes are read and written directly (imu_cdr: rclpy's Imu <-> Python
        # conversion was the largest per-sample cost of this node).
        self.sub = self.create_loop_subscription(Imu, topic_in, self._on_raw)
        self.watch_inputs([topic_in], self.p("stale_timeout_s"))
        self.exit_on_run_end()

    def _on_raw(self, raw: bytes) -> None:
        self.input_arrived()
        sec, nsec, x, frame = imu_sample(raw)
        self.relay(Input(sec * 1_000_000_000 + nsec, (x,), (sec, nsec, frame, x)))

    def take(self, inp: Input[tuple[int, int, bytes, float]]) -> None:
        if not self.readers_ready(self.pub):
            return  # the plant re-sends this sample (handshake); registers untouched
        sec, nsec, frame, x = inp.item
        self._writer.set_frame_id(frame)
        out = self._writer.bytes(sec, nsec, self.filter.step(x))  # same header as the sample
        self.ok_again(self.publish_answer(inp.ns, out, "samples"))

    def reset_state(self) -> None:
        self.filter.reset()


def main(args: list[str] | None = None) -> int:
    return spin_node(FilterNode, args)


if __name__ == "__main__":
    sys.exit(main())
