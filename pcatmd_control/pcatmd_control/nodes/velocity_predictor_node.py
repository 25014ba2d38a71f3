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

from sensor_msgs.msg import Imu, JointState

from pcatmd_control.law.velocity_predictor import VelocityPredictor
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.base import RelayNode
from pcatmd_control.nodes.joint_state_cdr import JointStateWriter
from pcatmd_control.nodes.relay import Input
from pcatmd_control.nodes.spin import spin_node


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
        self.create_loop_subscription(Imu, topic_acc, lambda raw: self.relay_imu(raw, "acceleration"))
        self.create_loop_subscription(JointState, topic_joint, self._on_joint)
        self.create_loop_subscription(JointState, topic_force, self._on_force)
        self.predictor = VelocityPredictor(spec.atmd, spec.dt)
        self.health = {"references": 0, "restarts": 0}
        self.start_relay(spec.dt, pub, ("acceleration", "joint_states", "force_command"))
        self._out = JointStateWriter([f"atmd{floor}"], 0, 1, 0)
        self.watch_inputs([topic_acc, topic_joint, topic_force], self.p("stale_timeout_s"))
        self.exit_on_run_end()

    def _on_joint(self, raw: bytes) -> None:
        got = self.joint_state_input(raw, "position", "velocity")
        if got is not None:
            ns, pos, vel, _ = got
            self.relay(Input(ns, (pos[0], vel[0]), "joint_states", answers=False))

    def _on_force(self, raw: bytes) -> None:
        got = self.joint_state_input(raw, "effort")
        if got is not None:
            # The force command completes a sample: its repeat (the plant's re-send) is answered again.
            self.relay(Input(got[0], (got[3][0],), "force_command", answers=True))

    def reset_state(self) -> None:
        super().reset_state()
        self.predictor.reset()

    def answer(self, ns: int, got: dict[str, tuple[float, ...]]) -> None:
        (a,), (stroke, v_meas), (u,) = got["acceleration"], got["joint_states"], got["force_command"]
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
