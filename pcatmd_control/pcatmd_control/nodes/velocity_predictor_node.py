"""velocity_predictor_node: the one-step reference-velocity predictor (Eqs. 16-18, Fig. 8).

For each sample k it pairs, by stamp, the floor's measured absolute acceleration
(``floor<j>/acceleration``, Imu), the ATMD's measured stroke (``atmd/joint_states`` position,
the corrector of Fig. 8) and the controller's force u[k] (``atmd/force_command`` effort), and
publishes the predicted relative velocity ``v_ref[k+1]`` on ``atmd/velocity_reference``
(JointState velocity, stamp = sample k) for the motor's velocity loop; all relative names. The
math is :class:`pcatmd_control.law.velocity_predictor.VelocityPredictor`. When a sample is skipped
(the controller was away: two answered stamps more than 1.5 periods apart) the predictor
restarts from the measured velocity instead of extrapolating an old prediction.
"""

from __future__ import annotations

import math
import struct
import sys

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState

from pcatmd_control.graph.stamps import BACK, LATE, REPEAT, BackStamps, classify_stamp
from pcatmd_control.law.velocity_predictor import VelocityPredictor
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.common import OK, WARN, PcatmdNode, spin_node
from pcatmd_control.nodes.imu_cdr import read_imu
from pcatmd_control.nodes.joint_state_cdr import JointStateWriter, read_joint_state

MAX_PENDING = 200


class VelocityPredictorNode(PcatmdNode):
    PARAMS = (prm.CLOCK, prm.MIN_SUBSCRIBERS, prm.STALE_TIMEOUT, prm.EXIT_ON_RUN_END, prm.ATMD,
              prm.SENSOR_QOS, prm.LATE_TOLERANCE)

    def __init__(self, **kwargs) -> None:
        super().__init__("velocity_predictor_node", **kwargs)
        spec = self.specimen()
        self.dt = spec.dt
        self._period_ns = round(spec.dt * 1e9)
        self._late_ns = self.late_tolerance_ns(spec.dt)
        floor = spec.atmd.floor
        clock = self.p("clock")
        self.realtime = clock == "realtime"
        topic_acc = self.atmd_topic("acceleration", floor)
        topic_joint = self.atmd_topic("joint_states", floor)
        topic_force = self.atmd_topic("force_command", floor)
        # Offers the liveliness the plant watches in lock-step (servo mode: it takes its commands here).
        self.pub = self.create_command_publisher(JointState, self.atmd_topic("velocity_reference", floor),
                                                 clock)
        self.create_loop_subscription(Imu, topic_acc, self._on_accel)
        self.create_loop_subscription(JointState, topic_joint, self._on_joint)
        self.create_loop_subscription(JointState, topic_force, self._on_force)
        self.predictor = VelocityPredictor(spec.atmd, spec.dt)
        self.health = {"references": 0, "restarts": 0, "rejected_samples": 0, "retransmissions": 0,
                       "stale_samples_dropped": 0, "time_jumps_back": 0, "out_of_order_dropped": 0}
        self._back: BackStamps[tuple[float, dict]] = BackStamps()
        self._acc: dict[int, float] = {}
        self._joint: dict[int, tuple[float, float]] = {}
        self._force: dict[int, float] = {}
        self._last_ns = -1
        self._last_out: bytes | None = None
        self._out = JointStateWriter([f"atmd{floor}"], 0, 1, 0)
        self.watch_inputs([topic_acc, topic_joint, topic_force], self.p("stale_timeout_s"))
        self.exit_on_run_end()

    def _on_accel(self, raw: bytes) -> None:
        self.input_arrived()
        try:
            sec, nsec, x = read_imu(raw)
        except (ValueError, struct.error):
            msg = deserialize_message(raw, Imu)
            sec, nsec, x = msg.header.stamp.sec, msg.header.stamp.nanosec, msg.linear_acceleration.x
        self._store(sec * 1_000_000_000 + nsec, x, self._acc)

    @staticmethod
    def _joint_values(raw: bytes) -> tuple[int, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        try:
            sec, nsec, pos, vel, eff = read_joint_state(raw)
        except (ValueError, struct.error):
            msg = deserialize_message(raw, JointState)
            sec, nsec = msg.header.stamp.sec, msg.header.stamp.nanosec
            pos, vel, eff = tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)
        return sec * 1_000_000_000 + nsec, pos, vel, eff

    def _on_joint(self, raw: bytes) -> None:
        self.input_arrived()
        ns, pos, vel, _ = self._joint_values(raw)
        if not pos or not vel:
            self.health["rejected_samples"] += 1
            return
        self._store(ns, (pos[0], vel[0]), self._joint)

    def _on_force(self, raw: bytes) -> None:
        self.input_arrived()
        ns, _, _, eff = self._joint_values(raw)
        if not eff:
            self.health["rejected_samples"] += 1
            return
        self._store(ns, eff[0], self._force)

    def _store(self, ns: int, value, store: dict) -> None:
        now = self.get_clock().now().nanoseconds if self.realtime else None
        kind = classify_stamp(ns, self._last_ns, now, self._late_ns)
        if kind == REPEAT:
            if store is self._force and self._last_out is not None:
                self.health["retransmissions"] += 1
                self.pub.publish(self._last_out)
            return
        if kind == BACK:
            series = self._back.back(ns, (value, store))
            if series is None:
                return  # a stray old input, or the first of a jump back: the next one tells
            self.time_jumped_back(series[0][0], self._last_ns)
            for pending in (self._acc, self._joint, self._force):
                pending.clear()
            self.predictor.reset()
            self._last_ns, self._last_out = -1, None
            for ns_i, (value_i, store_i) in series:
                self._store(ns_i, value_i, store_i)
            return
        if self._back.pending:
            self.health["out_of_order_dropped"] += self._back.new()
        if kind == LATE:
            self.health["stale_samples_dropped"] += 1
            self.count_input(False)
            return
        values = value if isinstance(value, tuple) else (value,)
        if not all(math.isfinite(v) for v in values):
            self.health["rejected_samples"] += 1
            self.health["last_rejected_t_s"] = ns * 1e-9
            self.count_input(False)
            self.set_status(WARN, "rejected non-finite input")
            return
        self.count_input(True)
        store[ns] = value
        if ns in self._acc and ns in self._joint and ns in self._force:
            if self.readers_ready(self.pub):  # else kept: the re-sent sample completes the set
                self._answer(ns)
        elif len(store) > MAX_PENDING:
            store.pop(min(store))

    def _answer(self, ns: int) -> None:
        a, (stroke, v_meas), u = self._acc.pop(ns), self._joint.pop(ns), self._force.pop(ns)
        for store in (self._acc, self._joint, self._force):
            for old in [s for s in store if s < ns]:
                del store[old]
        if self._last_ns >= 0 and ns - self._last_ns > 1.5 * self._period_ns:
            self.predictor.reset()  # a gap: the old prediction is not this sample's velocity
            self.health["restarts"] += 1
            self.get_logger().info(
                f"predictor restart: {(ns - self._last_ns) * 1e-9:.3f} s since the last answered sample "
                "(skipped samples): restarts from the measured velocity", throttle_duration_sec=1.0)
        v_ref = self.predictor.step(stroke, u, a, measured_velocity=v_meas)
        out = self._out.bytes(ns // 1_000_000_000, ns % 1_000_000_000, velocity=(v_ref,))
        self.pub.publish(out)
        self._last_ns, self._last_out = ns, out
        self.health["references"] += 1
        if self.level != OK and self.health["references"] % 200 == 0 and not self.inputs_stale:
            self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(VelocityPredictorNode, args)


if __name__ == "__main__":
    sys.exit(main())
