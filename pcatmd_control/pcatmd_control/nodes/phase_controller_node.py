"""phase_controller_node: the phase-control law of Eq. 12 as a ROS 2 node.

Pairs the filtered floor acceleration y_f[k] (``floor<j>/acceleration/filtered``, Imu) with the
ATMD's relative velocity v_rel[k] (``atmd/joint_states``, JointState velocity) *of the same
stamp* and publishes ``u[k] = Ga·(v_rel + ga·y_f)`` (:class:`PhaseControlLaw`, clipped to
``force_limit_n``) on ``atmd/force_command`` (JointState effort, stamp = sample k).

Parameters ``gains.Ga`` (N·s/m), ``gains.ga`` (s) and ``force_limit_n`` (N, > 0, ``inf`` = none)
are retunable while running. The set-parameters callback starts from success (other parameters
are not refused by accident) and refuses, with the reason in ``SetParametersResult.reason``:
non-finite values, ``force_limit_n <= 0``, changes to ``specimen.*`` (the model is fixed for a
run), and any gain set for which the paper's closed loop ``A + B·G·V`` of the specimen is not
Schur-stable. If no pair completes within ``stale_timeout_s`` while inputs arrive, the node says
so on /diagnostics.
"""

from __future__ import annotations

import math
import struct
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState

from pcatmd_control.complete_model import PhaseGains
from pcatmd_control.errors import PcatmdError, UnstableError
from pcatmd_control.nodes.common import ERROR, OK, WARN, PcatmdNode, data_qos, ns_stamp, spin_node, stamp_ns
from pcatmd_control.nodes.imu_cdr import read_imu
from pcatmd_control.phase_control import PhaseControlLaw

try:  # the gain-design module owns the stability check; same test if it is absent
    from pcatmd_control.gain_design import check_gains
except ImportError:  # pragma: no cover - only before gain_design exists
    def check_gains(specimen, gains, model=None):  # type: ignore[no-redef]
        model = model or specimen.complete_model()
        rho = model.spectral_radius(model.closed_loop(gains))
        if not rho < 1.0:
            raise UnstableError(f"gains: Ga={gains.Ga:g}, ga={gains.ga:g} make A+BGV unstable "
                                f"(spectral radius {rho:.6f} >= 1)")

MAX_PENDING = 200


class PhaseControllerNode(PcatmdNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("phase_controller_node", **kwargs)
        self.spec = self.specimen()
        self.model = self.spec.complete_model()
        Ga = float(self.param("gains.Ga", 420.7233))
        ga = float(self.param("gains.ga", 0.9026))
        limit = float(self.param("force_limit_n", math.inf))
        self.stale_timeout = float(self.param("stale_timeout_s", 0.5))
        gains = PhaseGains(Ga, ga)
        check_gains(self.spec, gains, self.model)
        self.law = PhaseControlLaw(gains, limit)
        floor = self.spec.atmd.floor
        self.joint = f"atmd{floor}"
        self.health = {"commands": 0, "saturated": 0, "retransmissions": 0, "rejected_samples": 0,
                       "stale_events": 0, "refused_parameter_sets": 0, "Ga": Ga, "ga": ga,
                       "force_limit_n": limit}
        self._acc: dict[int, float] = {}
        self._vel: dict[int, float] = {}
        self._last_ns = -1
        self._last_out: JointState | None = None
        self._out = JointState(name=[self.joint])
        self._pending_since: float | None = None  # when the oldest unpaired input arrived
        self.pub = self.create_publisher(JointState, self.topic("atmd/force_command"), data_qos())
        # raw=True: only the stamp and x are read, from the CDR bytes (imu_cdr: faster than rclpy's
        # conversion to a Python Imu).
        self.create_subscription(Imu, self.topic(f"floor{floor}/acceleration/filtered"), self._on_accel,
                                 data_qos(), raw=True)
        self.create_subscription(JointState, self.topic("atmd/joint_states"), self._on_joint, data_qos())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(0.1, self._check_stale)
        self.create_timer(1.0, self.publish_diagnostics)

    # --- parameters -----------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        Ga, ga, limit = self.law.gains.Ga, self.law.gains.ga, self.law.force_limit
        touched = False
        for p in params:
            if p.name.startswith("specimen."):
                return self._refuse(f"{p.name}: the specimen is fixed while running (restart the node)")
            if p.name in ("gains.Ga", "gains.ga", "force_limit_n"):
                try:
                    value = float(p.value)
                except (TypeError, ValueError):
                    return self._refuse(f"{p.name}: expected a number, got {p.value!r}")
                if math.isnan(value) or (p.name != "force_limit_n" and not math.isfinite(value)):
                    return self._refuse(f"{p.name}: must be a finite number, got {value}")
                touched = True
                if p.name == "gains.Ga":
                    Ga = value
                elif p.name == "gains.ga":
                    ga = value
                else:
                    limit = value
        if not touched:
            return result
        try:
            gains = PhaseGains(Ga, ga)
            law = PhaseControlLaw(gains, limit)
            check_gains(self.spec, gains, self.model)
        except PcatmdError as err:
            return self._refuse(str(err))
        self.law = law
        self.health.update(Ga=Ga, ga=ga, force_limit_n=limit)
        self.get_logger().info(f"gains set: Ga={Ga:g}, ga={ga:g}, force_limit_n={limit:g}")
        self.publish_diagnostics()
        return result

    def _refuse(self, reason: str) -> SetParametersResult:
        self.health["refused_parameter_sets"] += 1
        self.get_logger().warning(f"parameter set refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    # --- the loop -------------------------------------------------------------------------
    def _on_accel(self, raw: bytes) -> None:
        try:
            sec, nsec, x = read_imu(raw)
        except (ValueError, struct.error):  # not little-endian CDR: let rclpy convert it
            msg = deserialize_message(raw, Imu)
            sec, nsec, x = msg.header.stamp.sec, msg.header.stamp.nanosec, msg.linear_acceleration.x
        self._on_input(sec * 1_000_000_000 + nsec, x, self._acc, None)

    def _on_joint(self, msg: JointState) -> None:
        if not msg.velocity:
            self.health["rejected_samples"] += 1
            return
        self._on_input(stamp_ns(msg.header.stamp), msg.velocity[0], self._vel, msg.header)

    def _on_input(self, ns: int, value: float, store: dict[int, float], header) -> None:
        if ns <= self._last_ns:
            if ns == self._last_ns and self._last_out is not None and store is self._vel:
                self.health["retransmissions"] += 1
                self.pub.publish(self._last_out)
            return
        if not math.isfinite(value):
            self.health["rejected_samples"] += 1
            self.set_status(WARN, f"rejected non-finite input at t={ns * 1e-9:.3f} s")
            return
        store[ns] = value
        if ns in self._acc and ns in self._vel:
            if self.readers_ready(self.pub):  # else kept: the re-sent sample completes the pair
                self._answer(ns, header)
        elif self._pending_since is None:
            self._pending_since = time.monotonic()
        elif len(store) > MAX_PENDING:
            store.pop(min(store))

    def _answer(self, ns: int, header) -> None:
        y_f, v_rel = self._acc.pop(ns), self._vel.pop(ns)
        # Anything older than the pair just answered can never be paired any more.
        for store in (self._acc, self._vel):
            for old in [s for s in store if s < ns]:
                del store[old]
        u, saturated = self.law.force(v_rel, y_f)
        out = self._out  # refilled, not rebuilt: publish() serialises at the call
        out.header.stamp = ns_stamp(ns)  # the stamp of the pair (same sec/nanosec as its inputs)
        out.effort = [u]
        self.pub.publish(out)
        self._last_ns, self._last_out = ns, out
        self._pending_since = None if not (self._acc or self._vel) else time.monotonic()
        self.health["commands"] += 1
        if saturated:
            self.health["saturated"] += 1
            self.set_status(WARN, f"force saturated at {self.law.force_limit:g} N")
        elif self.level != OK and self.health["commands"] % 200 == 0:
            self.set_status(OK, "ok")

    def _check_stale(self) -> None:
        now = time.monotonic()
        stale = self._pending_since is not None and now - self._pending_since > self.stale_timeout
        if stale and self.level != ERROR:
            self.health["stale_events"] += 1
            missing = "atmd/joint_states" if self._acc else "filtered acceleration"
            self.set_status(ERROR, f"stale input: no {missing} to pair with within {self.stale_timeout:g} s")
        elif not stale and self.level == ERROR:
            self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(PhaseControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
