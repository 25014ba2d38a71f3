"""phase_controller_node: the phase-control law of Eq. 12 as a ROS 2 node.

Pairs the filtered floor acceleration y_f[k] (``floor<j>/acceleration/filtered``, Imu) with the
ATMD's relative velocity v_rel[k] (``atmd/joint_states``, JointState velocity) *of the same
stamp* and publishes ``u[k] = Ga·(v_rel + ga·y_f)`` (:class:`PhaseControlLaw`) through the
ATMD's interlock (:class:`pcatmd_control.law.interlock.Interlock`) on ``atmd/force_command``
(JointState effort, stamp = sample k). All three are relative names, resolved in the node's
namespace.

The interlock (docs/nodes.md "Interlocks"), on by default: the command is clamped so that |u| and
the motor's whole force ``|u + kd·stroke + cd·v_rel|`` stay within ``force_limit_n`` (default the
specimen's ``motor_force_n``; the stroke is the joint state's position); a stroke at
``interlock_stroke_fraction`` of the specimen's ``stroke_m``, a command beyond ten times the
motor force or a filtered acceleration beyond ``interlock_accel_bound_m_s2`` (or a non-finite one)
latch the passive TMD (u = 0) until re-armed (parameter ``interlock_rearm:=true`` or the
``atmd/rearm_interlock`` std_srvs/Trigger service); in real time the deadline guard does the same
when more than ``deadline_guard_fraction`` of the last ``deadline_guard_window`` samples got no
command in time. A trip is logged once as ERROR, sets /diagnostics to ERROR with the reason (its
state and counters are key-value entries: ``interlock``, ``interlock_trips``, ``interlock_reason``,
``clamped_samples``, ...) and is announced as an ``interlock_tripped`` event on
``experiment/events`` (recorded: ``pcatmd analyze`` fails the run).

The gains that ran are published on ``atmd/applied_gains`` (pcatmd_msgs_json ``applied_gains``,
transient-local, so a recorder has them whenever it started): one message with the first command
computed with a gain set, naming the stamp of that sample (``from_stamp_ns``) -- at start, and
again after each accepted parameter set that changes them. A bag then says which gains ran when,
not only the ones the run was started with (``pcatmd analyze`` reports a change mid-run).

Parameters ``gains.Ga`` (N·s/m), ``gains.ga`` (s), ``force_limit_n`` (N, 0 = the specimen's
motor_force_n, ``inf`` = none) and
``interlock_rearm`` are retunable while running; everything else is read-only. The descriptors
refuse a wrong type and a value outside the range (NaN, a negative gain); the set-parameters
callback, which starts from success, refuses with the reason in ``SetParametersResult.reason``:
non-finite gains, ``force_limit_n < 0`` and any gain set for which the paper's closed loop ``A +
B·G·V`` of the specimen is not Schur-stable. An input pair still incomplete after
``stale_timeout_s`` is reported (ERROR "stale input"), and no input at all for that long is STALE.
"""

from __future__ import annotations

import math
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from pcatmd_control.errors import PcatmdError, UnstableError
from pcatmd_control.law.interlock import (
    DEFAULT_ACCEL_BOUND,
    DEFAULT_GUARD_FRACTION,
    DEFAULT_GUARD_WINDOW,
    DEFAULT_TRIP_FRACTION,
    DeadlineGuard,
    Interlock,
    InterlockSettings,
)
from pcatmd_control.law.phase_control import PhaseControlLaw
from pcatmd_control.model.complete_model import CompleteModel, PhaseGains
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.base import RelayNode
from pcatmd_control.nodes.diagnostics import ERROR, OK, STALE, WARN
from pcatmd_control.nodes.joint_state_cdr import JointStateWriter
from pcatmd_control.nodes.qos import APPLIED_GAINS_QOS
from pcatmd_control.nodes.relay import MAX_PENDING, Input
from pcatmd_control.nodes.spin import spin_node
from pcatmd_msgs_json import applied_gains, event

FORCE_LIMIT = prm.ParamSpec("force_limit_n", 0.0, "double",
                          "clamp (N) of |u| and of the motor's whole force |u + kd·stroke + cd·v_rel|; "
                          "0 = the specimen's specimen.atmd.limits.motor_force_n (none if it gives "
                          "none), .inf = no clamp. Retunable", low=0.0, read_only=False)
INTERLOCK = prm.ParamSpec("interlock", True, "bool",
                          "stroke interlock, divergence detector and (real time) deadline guard on: a "
                          "trip latches the passive TMD (u = 0) until re-armed")
STROKE_FRACTION = prm.ParamSpec("interlock_stroke_fraction", DEFAULT_TRIP_FRACTION, "double",
                                "the stroke interlock trips at this fraction of the specimen's stroke_m",
                                low=1e-3, high=1.0)
ACCEL_BOUND = prm.ParamSpec("interlock_accel_bound_m_s2", DEFAULT_ACCEL_BOUND, "double",
                            "divergence: |filtered acceleration| beyond this trips (m/s²)", low=1e-6)
REARM = prm.ParamSpec("interlock_rearm", False, "bool",
                      "set true to re-arm a tripped interlock (it reads back false); or call the "
                      "atmd/rearm_interlock service (std_srvs/Trigger)", read_only=False)
GUARD_WINDOW = prm.ParamSpec("deadline_guard_window", DEFAULT_GUARD_WINDOW, "int",
                             "real time: the deadline guard's window (samples)", low=1, high=1_000_000)
GUARD_FRACTION = prm.ParamSpec("deadline_guard_fraction", DEFAULT_GUARD_FRACTION, "double",
                               "real time: more than this fraction of the window's samples without a "
                               "command in time trips the interlock (the loop would run delayed)",
                               low=0.0, high=1.0)


def check_gains(model: CompleteModel, gains: PhaseGains) -> None:
    """Refuse gains whose paper-model closed loop ``A + B·G·V`` is not Schur-stable (the test
    :func:`pcatmd_control.design.gain_design.check_gains` makes, without importing the design's
    optimiser: scipy.optimize would double this node's start-up)."""
    rho = model.spectral_radius(model.closed_loop(gains))
    if not rho < 1.0:
        raise UnstableError(f"gains: Ga={gains.Ga:g}, ga={gains.ga:g} make the closed loop A+BGV unstable "
                            f"(spectral radius {rho:.6f} >= 1)")


class PhaseControllerNode(RelayNode):
    PARAMS = (prm.CLOCK, prm.MIN_SUBSCRIBERS, prm.STALE_TIMEOUT, prm.EXIT_ON_RUN_END, FORCE_LIMIT, INTERLOCK,
              STROKE_FRACTION, ACCEL_BOUND, REARM, GUARD_WINDOW, GUARD_FRACTION, prm.ATMD, prm.SENSOR_QOS,
              prm.LATE_TOLERANCE)
    GAINS_RETUNABLE = True

    def __init__(self, **kwargs) -> None:
        super().__init__("phase_controller_node", **kwargs)
        self.spec = self.specimen()
        floor = self.spec.atmd.floor
        topic_acc = self.atmd_topic("filtered", floor)
        topic_joint = self.atmd_topic("joint_states", floor)
        clock = self.p("clock")
        self._period_ns = round(self.spec.dt * 1e9)
        self.stale_timeout = float(self.p("stale_timeout_s"))
        # Subscriptions first: they match with the plant and the filter (DDS discovery, in the
        # background) while the model below is built.
        # Offers the liveliness the plant watches in lock-step (a stalled controller is waited for,
        # a dead one is not).
        pub = self.create_command_publisher(JointState, self.atmd_topic("force_command", floor), clock)
        # raw=True: only the stamps and two floats are read, from the CDR bytes (imu_cdr,
        # joint_state_cdr: faster than rclpy's conversion to Python messages).
        self.create_loop_subscription(Imu, topic_acc, lambda raw: self.relay_imu(raw, "filtered"))
        self.create_loop_subscription(JointState, topic_joint, self._on_joint)
        self.model = self.spec.complete_model()
        Ga, ga = float(self.p("gains.Ga")), float(self.p("gains.ga"))
        limit = float(self.p("force_limit_n"))
        gains = PhaseGains(Ga, ga)
        check_gains(self.model, gains)
        # Eq. 12 unclipped: the interlock clamps (|u| and the motor's whole force, one rule for
        # the node and the offline simulator).
        self.law = PhaseControlLaw(gains)
        self.interlock = Interlock(self._interlock_settings(limit))
        limit = self.interlock.settings.force_limit_n
        self.guard = DeadlineGuard(int(self.p("deadline_guard_window")),
                                   float(self.p("deadline_guard_fraction")))
        self.pub_events = self.create_events_publisher()
        self._run_id = ""
        self.subscribe_run_metadata(self._on_metadata)
        from std_srvs.srv import Trigger

        self.create_service(Trigger, self.atmd_topic("rearm_interlock", floor), self._on_rearm)
        self._pos: dict[int, float] = {}
        self._first_ns: int | None = None
        self.pub_gains = self.create_publisher(String, self.atmd_topic("applied_gains", floor),
                                               APPLIED_GAINS_QOS)
        # The first command computed with a gain set announces it (with that sample's stamp).
        self._gains_reason: str | None = "start"
        self._log_gains_origin(Ga, ga)
        self.health = {"commands": 0, "saturated": 0, "stale_events": 0, "refused_parameter_sets": 0,
                       "Ga": Ga, "ga": ga, "force_limit_n": limit, "deadline_guard_misses": 0}
        self.health.update(self.interlock.status())
        self.start_relay(self.spec.dt, pub, ("filtered", "joint_states"))
        self._out = JointStateWriter([f"atmd{floor}"], 0, 0, 1)
        self._pending_since: float | None = None  # when the oldest unpaired input arrived
        self._pair_stale = False
        self._saturated_at = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.watch_inputs([topic_acc, topic_joint], self.stale_timeout)
        self.create_steady_timer(max(0.01, self.stale_timeout / 5.0), self._check_pairs)
        self.exit_on_run_end()

    # --- parameters -----------------------------------------------------------------------
    def _log_gains_origin(self, Ga: float, ga: float) -> None:
        """Say which gains run and where they came from; warn when a specimen was given without
        gains, so the node runs the repo's paper-specimen gains (not designed for that specimen)."""
        overrides = {n: p.value for n, p in self._parameter_overrides.items()}
        origin = self.gains_origin(overrides)
        if origin:
            self.get_logger().info(f"gains: Ga={Ga:g} N·s/m, ga={ga:g} s ({origin})")
        elif any(n.startswith("specimen.") for n in overrides):
            self.get_logger().warning(
                f"gains: Ga={Ga:g} N·s/m, ga={ga:g} s are the repo's config/paper_specimen.yaml gains "
                "(no gains.Ga/gains.ga, nor a gains block for this ATMD, were given): they were not "
                "designed for this specimen; pass the gains.yaml `pcatmd design` writes for it")

    def _interlock_settings(self, limit: float) -> InterlockSettings:
        """This ATMD's interlock: the clamp at ``limit`` N (0 = the specimen's motor_force_n), the
        stroke interlock at interlock_stroke_fraction·stroke_m and the divergence bounds; with
        ``interlock`` false only the clamp."""
        s = InterlockSettings.for_atmd(self.spec.atmd, self.spec.limits, None if limit == 0 else limit,
                                       float(self.p("interlock_stroke_fraction")),
                                       accel_bound_m_s2=float(self.p("interlock_accel_bound_m_s2")))
        if not self.p("interlock"):
            from dataclasses import replace

            s = replace(s, stroke_trip_m=math.inf, command_bound_n=math.inf, accel_bound_m_s2=math.inf)
        return s

    def _on_metadata(self, msg: String) -> None:
        try:
            import json

            self._run_id = str(json.loads(msg.data).get("run_id") or "")
        except (ValueError, AttributeError):
            pass

    def _run_t(self, ns: int) -> float:
        """Time (s) of the sample stamped ``ns`` from the first sample this node answered (lock-step:
        k·Δt; real time: from the run's first sample, as the analysis counts)."""
        if self._first_ns is None:
            self._first_ns = ns
        return (ns - self._first_ns) * 1e-9

    def _trip(self, kind: str, reason: str, ns: int) -> None:
        """Latch the passive TMD, log once as ERROR, say it on /diagnostics and as an event."""
        if not self.interlock.trip(kind, reason, self._run_t(ns)):
            return
        self._announce_trip(ns)

    def _announce_trip(self, ns: int) -> None:
        reason = self.interlock.trip_reason or ""
        self.get_logger().error(f"interlock tripped at t={self.interlock.trip_t:.3f} s, the ATMD is passive "
                                f"(u = 0) until re-armed: {reason}")
        self.health.update(self.interlock.status())
        self.set_status(ERROR, f"interlock tripped: {reason}")
        self.pub_events.publish(String(data=event(
            "interlock_tripped", self._run_id, reason=reason, source=self.get_fully_qualified_name(),
            details={"kind": self.interlock.trip_kind, "stamp_ns": int(ns)})))
        self.publish_diagnostics()

    def _rearm(self) -> bool:
        if not self.interlock.rearm():
            return False
        self.get_logger().warning("interlock re-armed: control resumes")
        self.guard = DeadlineGuard(self.guard.window, self.guard.max_fraction)
        self.health.update(self.interlock.status())
        self.set_status(OK, "interlock re-armed")
        self.pub_events.publish(String(data=event("interlock_rearmed", self._run_id,
                                                  source=self.get_fully_qualified_name())))
        return True

    def _rearm_from_parameter(self) -> None:
        self.destroy_timer(self._rearm_timer)
        self._rearm()
        from rclpy.parameter import Parameter

        self.set_parameters([Parameter("interlock_rearm", Parameter.Type.BOOL, False)])

    def _on_rearm(self, request, response):
        response.success = self._rearm()
        response.message = "re-armed" if response.success else "the interlock was not tripped"
        return response

    def _on_set_parameters(self, params) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        Ga, ga, limit = self.law.gains.Ga, self.law.gains.ga, self.interlock.settings.force_limit_n
        touched = False
        for p in params:
            if p.name == "interlock_rearm":
                if p.value is True:
                    # Re-armed after this callback returns (it reads back false).
                    self._rearm_timer = self.create_steady_timer(0.001, self._rearm_from_parameter)
                continue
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
        if limit == 0:  # as at start: the specimen's motor_force_n
            limit = self._interlock_settings(0.0).force_limit_n
        if not limit > 0:
            return self._refuse(f"force_limit_n: must be >= 0 N (0 = the specimen's motor_force_n, "
                                f".inf = no clamp), got {limit}")
        try:
            gains = PhaseGains(Ga, ga)
            law = PhaseControlLaw(gains)
            check_gains(self.model, gains)
        except PcatmdError as err:
            return self._refuse(str(err))
        if (Ga, ga, limit) != (self.law.gains.Ga, self.law.gains.ga, self.interlock.settings.force_limit_n):
            self._gains_reason = "parameter_set"
        self.law = law
        from dataclasses import replace

        self.interlock.settings = replace(self.interlock.settings, force_limit_n=limit)
        self.health.update(Ga=Ga, ga=ga, force_limit_n=limit)
        self.get_logger().info(f"gains set: Ga={Ga:g}, ga={ga:g}, force_limit_n={limit:g}")
        self.publish_diagnostics(force=True)
        return result

    def _refuse(self, reason: str) -> SetParametersResult:
        self.health["refused_parameter_sets"] += 1
        self.get_logger().warning(f"parameter set refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    # --- the loop -------------------------------------------------------------------------
    def _on_joint(self, raw: bytes) -> None:
        got = self.joint_state_input(raw, "velocity")
        if got is None:
            return
        ns, pos, vel, _ = got
        # The stroke (the interlock's): 0 when a writer sends none (the stroke interlock and the
        # clamp's spring term then see no stroke).
        self._pos[ns] = float(pos[0]) if pos else 0.0
        if len(self._pos) > MAX_PENDING:
            self._pos.pop(min(self._pos))
        # A repeat of the joint state (the plant's re-send) is answered from the cache.
        self.relay(Input(ns, (vel[0],), "joint_states", answers=True))

    def take(self, inp: Input[str]) -> None:
        super().take(inp)  # paired by stamp (answered once complete)
        if self._pending_since is None and self.inputs.waiting():
            self._pending_since = time.monotonic()

    def reset_state(self) -> None:
        super().reset_state()
        self._pending_since = None

    def answer(self, ns: int, got: dict[str, tuple[float, ...]]) -> None:
        (y_f,), (v_rel,) = got["filtered"], got["joint_states"]
        stroke = self._pos.pop(ns, 0.0)
        for old in [s for s in self._pos if s < ns]:
            del self._pos[old]
        if self.realtime:
            self._guard(ns)
        u_law, _ = self.law.force(v_rel, y_f)
        was = self.interlock.tripped
        u = self.interlock.command(u_law, stroke, v_rel, y_f, self._run_t(ns))
        saturated = not self.interlock.tripped and u != u_law
        if self.interlock.tripped and not was:
            self._announce_trip(ns)
        if self._gains_reason is not None:
            self._announce_gains(ns)
        # The stamp of the pair (same sec/nanosec as its inputs).
        out = self._out.bytes(ns // 1_000_000_000, ns % 1_000_000_000, effort=(u,))
        commands = self.publish_answer(ns, out, "commands")
        self._pending_since = time.monotonic() if self.inputs.waiting() else None
        if commands % 20 == 0 or saturated:
            self.health.update(self.interlock.status())
        if self.interlock.tripped:
            return  # ERROR stays until re-armed
        if saturated:
            self.health["saturated"] += 1
            limit = self.interlock.settings.force_limit_n
            if "force_limit" not in self.conditions:
                self.get_logger().warning(f"command clamped: motor force limit {limit:g} N at "
                                          f"t={ns * 1e-9:.3f} s")
            self._saturated_at = commands
            self.set_condition("force_limit", WARN, f"command clamped: motor force limit {limit:g} N")
        elif commands % self.OK_EVERY == 0:
            if "force_limit" in self.conditions and commands - self._saturated_at >= self.OK_EVERY:
                self.get_logger().info("force limit: commands back inside the motor force limit")
                self.clear_condition("force_limit")
            self.ok_again(commands, also=not self._pair_stale)

    def _guard(self, ns: int) -> None:
        """Real time: every sample since the last answered one that got no command, and this one
        if its command goes out later than one period after its stamp, counts as a miss, once the
        loop runs at the sample rate (:meth:`DeadlineGuard.answer`: the plant's handshake re-sends
        of sample 0 are not misses)."""
        if not self.p("interlock"):
            return
        tripped = self.guard.answer(ns, self.rule.last_ns, self.get_clock().now().nanoseconds,
                                    self._period_ns)
        self.health["deadline_guard_misses"] = self.guard.misses
        if tripped and not self.interlock.tripped:
            g = self.guard
            self._trip("deadline", f"deadline guard: {g.window_misses} of the last {g.window} "
                                   f"samples had no command in time (more than "
                                   f"{self.guard.max_fraction:.0%}): the loop would "
                                   "run with extra delay", ns)

    def _announce_gains(self, ns: int) -> None:
        """Publish the gains the command of sample ``ns`` (stamp, ns) is the first to use."""
        g = self.law.gains
        self.pub_gains.publish(String(data=applied_gains(
            self.get_fully_qualified_name(), g.Ga, g.ga, self.interlock.settings.force_limit_n, ns,
            self._gains_reason or "start", self.health["commands"])))
        self._gains_reason = None

    def _check_pairs(self) -> None:
        if self.inputs_stale:
            return  # no input at all: STALE already says it
        now = time.monotonic()
        stale = self._pending_since is not None and now - self._pending_since > self.stale_timeout
        if stale and not self._pair_stale:
            self._pair_stale = True
            self.health["stale_events"] += 1
            missing = "atmd/joint_states" if "filtered" in self.inputs.waiting() else "filtered acceleration"
            self.get_logger().error(f"stale input: no {missing} to pair with within {self.stale_timeout:g} s")
            self.set_status(ERROR, f"stale input: no {missing} to pair with")
        elif not stale and self._pair_stale:
            self._pair_stale = False
            if self.level in (ERROR, STALE):
                self.set_status(OK, "ok")


def main(args: list[str] | None = None) -> int:
    return spin_node(PhaseControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
