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

import sys
from typing import Any

from sensor_msgs.msg import Imu, JointState

from pcatmd_control.law.velocity_predictor import VelocityPredictor
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.base import RelayNode
from pcatmd_control.nodes.imu_cdr import imu_sample
from pcatmd_control.nodes.joint_state_cdr import JointStateWriter, joint_state_sample
from pcatmd_control.nodes.relay import Input
from pcatmd_control.nodes.spin import spin_node

MAX_PENDING = 200


class VelocityPredictorNode(RelayNode):
    PARAMS = (prm.CLOCK, prm.MIN_SUBSCRIBERS, prm.STALE_TIMEOUT, prm.EXIT_ON_RUN_END, prm.ATMD,
              prm.SENSOR_QOS, prm.LATE_TOLERANCE)

    def __init__(self, **kwargs) -> None:
        super().__init__("velocity_predictor_node", **kwargs)
        spec = self.specimen()
        self.dt = spec.dt
        self._period_ns = round(spec.dt * 1e9)
        floor = spec.atmd.floor
        topic_acc = self.atmd_topic("acceleration", floor)
        topic_joint = self.atmd_topic("joint_states", floor)
        topic_force = self.atmd_topic("force_command", floor)
        # Offers the liveliness the plant watches in lock-step (servo mode: it takes its commands here).
        pub = self.create_command_publisher(JointState, self.atmd_topic("velocity_reference", floor),
                                            self.p("clock"))
        self.create_loop_subscription(Imu, topic_acc, self._on_accel)
        self.create_loop_subscription(JointState, topic_joint, self._on_joint)
        self.create_loop_subscription(JointState, topic_force, self._on_force)
        self.predictor = VelocityPredictor(spec.atmd, spec.dt)
        self.health = {"references": 0, "restarts": 0}
        self.start_relay(spec.dt, pub)
        self._acc: dict[int, float] = {}
        self._joint: dict[int, tuple[float, float]] = {}
        self._force: dict[int, float] = {}
        self._out = JointStateWriter([f"atmd{floor}"], 0, 1, 0)
        self.watch_inputs([topic_acc, topic_joint, topic_force], self.p("stale_timeout_s"))
        self.exit_on_run_end()

    def _on_accel(self, raw: bytes) -> None:
        self.input_arrived()
        sec, nsec, x, _ = imu_sample(raw)
        self.relay(Input(sec * 1_000_000_000 + nsec, (x,), (x, self._acc), answers=False))

    def _on_joint(self, raw: bytes) -> None:
        self.input_arrived()
        sec, nsec, pos, vel, _ = joint_state_sample(raw)
        if not pos or not vel:
            self.health["rejected_samples"] += 1
            return
        value = (pos[0], vel[0])
        self.relay(Input(sec * 1_000_000_000 + nsec, value, (value, self._joint), answers=False))

    def _on_force(self, raw: bytes) -> None:
        self.input_arrived()
        sec, nsec, _, _, eff = joint_state_sample(raw)
        if not eff:
            self.health["rejected_samples"] += 1
            return
        # The force command completes a sample: its repeat (the plant's re-send) is answered again.
        self.relay(Input(sec * 1_000_000_000 + nsec, (eff[0],), (eff[0], self._force)))

    def take(self, inp: Input[tuple[Any, dict[int, Any]]]) -> None:
        ns, (value, store) = inp.ns, inp.item
        store[ns] = value
        if ns in self._acc and ns in self._joint and ns in self._force:
            if self.readers_ready(self.pub):  # else kept: the re-sent sample completes the set
                self._answer(ns)
        elif len(store) > MAX_PENDING:
            store.pop(min(store))

    def reset_state(self) -> None:
        for pending in (self._acc, self._joint, self._force):
            pending.clear()
        self.predictor.reset()

    def _answer(self, ns: int) -> None:
        a, (stroke, v_meas), u = self._acc.pop(ns), self._joint.pop(ns), self._force.pop(ns)
        for store in (self._acc, self._joint, self._force):
            for old in [s for s in store if s < ns]:
                del store[old]
        last_ns = self.rule.last_ns
        if last_ns >= 0 and ns - last_ns > 1.5 * self._period_ns:
            self.predictor.reset()  # a gap: the old prediction is not this sample's velocity
            self.health["restarts"] += 1
            self.get_logger().info(
                f"predictor restart: {(ns - last_ns) * 1e-9:.3f} s since the last answered sample "
                "(skipped samples): restarts from the measured velocity", throttle_duration_sec=1.0)
        v_ref = self.predictor.step(stroke, u, a, measured_velocity=v_meas)
        out = self._out.bytes(ns // 1_000_000_000, ns % 1_000_000_000, velocity=(v_ref,))
        self.ok_again(self.publish_answer(ns, out, "references"))


def main(args: list[str] | None = None) -> int:
    return spin_node(VelocityPredictorNode, args)


if __name__ == "__main__":
    sys.exit(main())
