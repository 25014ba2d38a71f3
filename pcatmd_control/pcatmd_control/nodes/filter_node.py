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

import math
import struct
import sys

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.graph.stamps import BACK, LATE, REPEAT, BackStamps, classify_stamp
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.common import OK, WARN, PcatmdNode, spin_node, writer_qos
from pcatmd_control.nodes.imu_cdr import ImuWriter, frame_id_of, read_imu


class FilterNode(PcatmdNode):
    PARAMS = (prm.CLOCK, prm.MIN_SUBSCRIBERS, prm.STALE_TIMEOUT, prm.EXIT_ON_RUN_END, prm.ATMD,
              prm.SENSOR_QOS, prm.LATE_TOLERANCE)

    def __init__(self, **kwargs) -> None:
        super().__init__("filter_node", **kwargs)
        spec = self.specimen()
        self.filter = IirFilter(spec.filter.sos)
        floor = spec.atmd.floor
        self.realtime = self.p("clock") == "realtime"
        self._late_ns = self.late_tolerance_ns(spec.dt)
        self.health = {"samples": 0, "rejected_samples": 0, "retransmissions": 0, "stale_samples_dropped": 0,
                       "time_jumps_back": 0, "out_of_order_dropped": 0}
        self._back: BackStamps[tuple[int, int, bytes, float]] = BackStamps()
        self._last_ns = -1
        self._last_out: bytes | None = None
        self._writer = ImuWriter()
        topic_in = self.atmd_topic("acceleration", floor)
        self.pub = self.create_publisher(Imu, self.atmd_topic("filtered", floor), writer_qos(self.p("clock")))
        # raw=True: the CDR bytes are read and written directly (imu_cdr: rclpy's Imu <-> Python
        # conversion was the largest per-sample cost of this node).
        self.sub = self.create_loop_subscription(Imu, topic_in, self._on_raw)
        self.watch_inputs([topic_in], self.p("stale_timeout_s"))
        self.exit_on_run_end()

    def _on_raw(self, raw: bytes) -> None:
        self.input_arrived()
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
        now = self.get_clock().now().nanoseconds if self.realtime else None
        kind = classify_stamp(ns, self._last_ns, now, self._late_ns)
        if kind == REPEAT:
            if self._last_out is not None:
                self.health["retransmissions"] += 1
                self.pub.publish(self._last_out)
            return
        if kind == BACK:
            series = self._back.back(ns, (sec, nsec, frame, x))
            if series is None:
                return  # a stray old sample, or the first of a jump back: the next one tells
            self.time_jumped_back(series[0][0], self._last_ns)
            self.filter.reset()
            self._last_ns, self._last_out = -1, None
            for _, item in series:
                self._on_sample(*item)
            return
        if self._back.pending:
            self.health["out_of_order_dropped"] += self._back.new()
        if kind == LATE:
            self.health["stale_samples_dropped"] += 1  # answering it would miss its deadline anyway
            self.count_input(False)
            return
        if not self.readers_ready(self.pub):
            return  # the plant re-sends this sample (handshake); registers untouched
        if not math.isfinite(x):
            self.health["rejected_samples"] += 1
            self.health["last_rejected_t_s"] = ns * 1e-9
            self.count_input(False)
            self.set_status(WARN, "rejected non-finite samples")
            return
        self.count_input(True)
        self._writer.set_frame_id(frame)
        out = self._writer.bytes(sec, nsec, self.filter.step(x))  # same header as the sample
        self._last_ns, self._last_out = ns, out
        self.health["samples"] += 1
        self.pub.publish(out)
        if self.level != OK and self.health["samples"] % 200 == 0 and not self.inputs_stale:
            self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(FilterNode, args)


if __name__ == "__main__":
    sys.exit(main())
