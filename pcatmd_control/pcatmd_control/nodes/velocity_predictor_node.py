"""velocity_predictor_node: the one-step reference-velocity predictor (Eqs. 16-18, Fig. 8).

For each sample k it pairs, by stamp, the floor's measured absolute acceleration
(``floor<j>/acceleration``, Imu), the ATMD's measured stroke (``atmd/joint_states`` position,
the corrector of Fig. 8) and the controller's force u[k] (``atmd/force_command`` effort), and
publishes the predicted relative velocity ``v_ref[k+1]`` on ``atmd/velocity_reference``
(JointState velocity, stamp = sample k) for the motor's velocity loop. The math is
:class:`pcatmd_control.velocity_predictor.VelocityPredictor`. When a sample is skipped (the
controller was away) the predictor restarts from the measured velocity instead of extrapolating
an old prediction.
"""

from __future__ import annotations

import math
import sys

from sensor_msgs.msg import Imu, JointState

from pcatmd_control.nodes.common import OK, WARN, PcatmdNode, data_qos, sample_ns, spin_node, stamp_ns
from pcatmd_control.velocity_predictor import VelocityPredictor

MAX_PENDING = 200


class VelocityPredictorNode(PcatmdNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("velocity_predictor_node", **kwargs)
        spec = self.specimen()
        self.dt = spec.dt
        self.predictor = VelocityPredictor(spec.atmd, spec.dt)
        floor = spec.atmd.floor
        self.joint = f"atmd{floor}"
        self.health = {"references": 0, "restarts": 0, "rejected_samples": 0, "retransmissions": 0}
        self._acc: dict[int, float] = {}
        self._joint: dict[int, tuple[float, float]] = {}
        self._force: dict[int, float] = {}
        self._last_ns = -1
        self._last_out: JointState | None = None
        self._out = JointState(name=[self.joint])
        self.pub = self.create_publisher(JointState, self.topic("atmd/velocity_reference"), data_qos())
        self.create_subscription(Imu, self.topic(f"floor{floor}/acceleration"), self._on_accel, data_qos())
        self.create_subscription(JointState, self.topic("atmd/joint_states"), self._on_joint, data_qos())
        self.create_subscription(JointState, self.topic("atmd/force_command"), self._on_force, data_qos())
        self.create_timer(1.0, self.publish_diagnostics)

    def _on_accel(self, msg: Imu) -> None:
        self._store(stamp_ns(msg.header.stamp), msg.linear_acceleration.x, self._acc, msg.header)

    def _on_joint(self, msg: JointState) -> None:
        if not msg.position or not msg.velocity:
            self.health["rejected_samples"] += 1
            return
        self._store(stamp_ns(msg.header.stamp), (msg.position[0], msg.velocity[0]), self._joint, msg.header)

    def _on_force(self, msg: JointState) -> None:
        if not msg.effort:
            self.health["rejected_samples"] += 1
            return
        self._store(stamp_ns(msg.header.stamp), msg.effort[0], self._force, msg.header)

    def _store(self, ns: int, value, store: dict, header) -> None:
        if ns <= self._last_ns:
            if ns == self._last_ns and store is self._force and self._last_out is not None:
                self.health["retransmissions"] += 1
                self.pub.publish(self._last_out)
            return
        values = value if isinstance(value, tuple) else (value,)
        if not all(math.isfinite(v) for v in values):
            self.health["rejected_samples"] += 1
            self.set_status(WARN, f"rejected non-finite input at t={ns * 1e-9:.3f} s")
            return
        store[ns] = value
        if ns in self._acc and ns in self._joint and ns in self._force:
            if self.readers_ready(self.pub):  # else kept: the re-sent sample completes the set
                self._answer(ns, header)
        elif len(store) > MAX_PENDING:
            store.pop(min(store))

    def _answer(self, ns: int, header) -> None:
        a, (stroke, v_meas), u = self._acc.pop(ns), self._joint.pop(ns), self._force.pop(ns)
        for store in (self._acc, self._joint, self._force):
            for old in [s for s in store if s < ns]:
                del store[old]
        k = round(ns * 1e-9 / self.dt)
        if self._last_ns >= 0 and sample_ns(k - 1, self.dt) != self._last_ns:
            self.predictor.reset()  # a gap: the old prediction is not this sample's velocity
            self.health["restarts"] += 1
        v_ref = self.predictor.step(stroke, u, a, measured_velocity=v_meas)
        out = self._out  # refilled, not rebuilt: publish() serialises at the call
        out.header.stamp = header.stamp
        out.velocity = [v_ref]
        self.pub.publish(out)
        self._last_ns, self._last_out = ns, out
        self.health["references"] += 1
        if self.level != OK and self.health["references"] % 200 == 0:
            self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(VelocityPredictorNode, args)


if __name__ == "__main__":
    sys.exit(main())
