"""plant_node: the simulated shaking table (frame + ATMD) playing a ground motion, as a ROS 2 node.

A thin shell over :class:`pcatmd_sim.plant.shaking_table.ShakingTablePlant`. Every sample k it
publishes (docs/topics.md; relative names, resolved in the node's namespace):
``ground/acceleration``, ``floor<j>/acceleration`` (measured, + seeded noise),
``atmd/joint_states`` (stroke, relative velocity, applied force), ``structure/response`` (ground
truth of every floor and the slider), and in lock-step ``/clock``. Once, at start, it publishes
the run metadata (pcatmd_msgs_json ``run_metadata``) on ``experiment/run_metadata``
(transient-local: a recorder started later still gets it), so a bag recorded from a hand-written
``ros2 run`` script stands on its own.

Clock modes (parameter ``clock``):

``lockstep``
    Sample k is stamped k·Δt and ``/clock`` says k·Δt (the other nodes run ``use_sim_time:=true``).
    Publish sample k, wait for the command stamped k (``atmd/force_command`` effort in force
    mode, ``atmd/velocity_reference`` velocity in servo-velocity mode), then advance. Nothing
    blocks: the wait is a deadline checked by a timer on the steady clock. Sample 0 is re-sent
    every ``handshake_period_s`` until the first command arrives or ``startup_timeout_s`` passes
    (discovery may still be matching endpoints); the other nodes answer a repeated stamp from
    their cache, so nothing is computed twice. The wall clock never changes a lock-step result:
    a command that is not there within ``command_timeout_s`` is waited for as long as its
    writer is alive (matched, its liveliness -- lease ``command_liveliness_s`` -- not lost; a
    stalled machine or a SIGSTOPped node keeps it), at most ``stall_timeout_s``; only when the
    writer is gone (killed, exited) or that long wait is over does the plant put the ATMD on the
    passive TMD for that sample (u = 0; in servo mode the passive TMD's reference velocity,
    Eq. 18 with u = 0), said on /diagnostics; while passive, the plant waits at most
    ``fallback_wait_s`` per sample and takes control back as soon as commands answer again.
    Reliable, lossless topics.
``realtime``
    No ``/clock``: samples are stamped with the node clock when they are taken. A 200 Hz timer
    on the steady clock; at tick k+1 the latest command is applied: the one answering sample k if
    it came in time, else (a deadline miss, counted) the previous one held, and after
    ``command_timeout_s`` without any command the passive TMD. A command older than one period
    when it arrives is dropped and counted (``stale_commands_dropped``, on /diagnostics and in the
    result meta). Sensor-to-command latency is measured per sample.

Cases ``uncontrolled`` and ``passive`` need no controller: the plant runs at ``free_run_rate_hz``
samples/s of wall time (lock-step) or 200 Hz (real time).

Before sample 0 the plant waits (deadline ``startup_timeout_s``) until each topic listed in
``wait_subscribers`` (``"topic:N"``, relative to the namespace) has N subscribers, so a recorder
or the controllers see the whole record. At the end it announces ``run_finished`` on
``experiment/events``, writes the measured time histories to ``result_file`` (``.npz``, if set)
and exits (``exit_when_done``).

Several ATMDs (a config listing them under ``specimen.atmds``): the plant simulates the whole
building and every ATMD; ATMD ``<name>``'s topics (its floor's acceleration, its joint states,
its command, the run's events) are in the child namespace ``atmd_<name>/`` where its node set
runs (docs/topics.md "Several ATMDs"), ``structure/response`` has one ``atmd<j>`` joint per ATMD,
and each ATMD has its own fallback: one whose command does not come runs as the passive TMD for
that sample while the others keep their commands. The result file's per-ATMD arrays are then
``(n, m)`` and its meta has ``floors`` and ``atmds`` (per-ATMD fallback counts).
"""

from __future__ import annotations

import collections
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.graph.stamps import periods_without_a_sample, within
from pcatmd_control.graph.topic_names import run_topic
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.base import PcatmdNode, sample_ns
from pcatmd_control.nodes.diagnostics import ERROR, OK, WARN, RejectCounter
from pcatmd_control.nodes.imu_cdr import ImuWriter
from pcatmd_control.nodes.joint_state_cdr import JointStateWriter, clock_bytes, joint_state_sample
from pcatmd_control.nodes.qos import COMMAND_LIVELINESS_S, EVENTS_TOPIC, with_liveliness, writer_qos
from pcatmd_control.nodes.spin import spin_node
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from pcatmd_msgs_json import SchemaError, decode, encode, event, new_run_id, run_metadata
from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD, MAX_NOISE_STD, accelerometer_noise
from pcatmd_sim.plant.shaking_table import (
    ACTUATORS,
    CASES,
    DEFAULT_FRICTION,
    ENCODER_RESOLUTION_M,
    Friction,
    ServoLoop,
    ShakingTablePlant,
)

S = prm.ParamSpec
PARAMS = (
    prm.CLOCK,
    S("case", "pca_atmd", "str", "what runs: uncontrolled (slider locked), passive (u = 0) or pca_atmd",
      choices=CASES),
    S("actuator", "force", "str", "force: u is applied; servo_velocity: the motor's velocity loop "
      "tracks atmd/velocity_reference (Sec. 4.3)", choices=ACTUATORS),
    S("record", "", "str", "ground motion by name (`pcatmd records`), e.g. el_centro; or use record_file"),
    S("record_file", "", "str", "ground acceleration file (m/s² at Δt): .npy, or text with one value per "
      "line; takes precedence over record"),
    S("pga_gal", 0.0, "double", "scale the named record to this PGA (gal = cm/s²); 0 = unscaled", low=0.0,
      high=1e5),
    S("duration_s", 0.0, "double", "play only the first duration_s of the record (s); 0 = all", low=0.0),
    S("noise_seed", -1, "int", "accelerometer noise seed; -1 = no noise", low=-1),
    S("noise_std", DEFAULT_NOISE_STD, "double", "accelerometer noise standard deviation (m/s²)", low=0.0,
      high=MAX_NOISE_STD),
    S("friction", False, "bool", "slider friction on (Coulomb + viscous; assumed values: the paper "
      "gives none)"),
    S("friction_coulomb_n", DEFAULT_FRICTION.coulomb_n, "double", "Coulomb friction force (N)", low=0.0),
    S("friction_viscous_n_s_per_m", DEFAULT_FRICTION.viscous_n_s_per_m, "double",
      "viscous friction coefficient (N·s/m)", low=0.0),
    S("quantize", False, "bool", "quantise stroke and velocity to the encoder (40e-3/131072 m per count)"),
    S("servo_bandwidth_hz", 80.0, "double", "servo_velocity: velocity-loop bandwidth (Hz)", low=1e-3,
      high=1e5),
    S("servo_integral_hz", 10.0, "double", "servo_velocity: integral corner of the PI loop (Hz)", low=0.0,
      high=1e5),
    S("servo_substeps", 10, "int", "servo_velocity: inner steps per sample (10 = 2 kHz)", low=1, high=10000),
    S("command_timeout_s", 0.2, "double", "real time: no command for this long (s) -> passive TMD fallback. "
      "Lock-step: a command this late puts its ATMD on the passive TMD only if its writer is gone "
      "(liveliness lost, or none matched); a live one is waited for (stall_timeout_s)", low=1e-4,
      high=3600.0),
    S("stall_timeout_s", 10.0, "double", "lock-step: the longest wait (s) for a sample's command while its "
      "writer is alive; then the passive TMD (a live controller that no longer answers: its filter died)",
      low=1e-3, high=86400.0),
    S("command_liveliness_s", COMMAND_LIVELINESS_S, "double", "liveliness lease (s) the plant's leased "
      "command reader asks (pcatmd's writers offer 1 s): their liveliness tells a dead writer from a "
      "late one. Writers offering no lease or a longer one (ros2 topic pub, ros2_control, a replayed "
      "bag) are taken by a second reader that asks none, while no leased writer is matched; for them "
      "the command timeout decides. 0 = no leased reader (every writer: the command timeout decides)",
      low=0.0, high=3600.0),
    S("command_stamp_tolerance_s", 0.05, "double", "real time: a command whose stamp is not one of the "
      "plant's samples (a third-party writer stamping with its own clock) is applied to the current "
      "sample when its stamp is within this (s) of that sample's; 0 = only the plant's own stamps",
      low=0.0, high=60.0),
    prm.SENSOR_QOS,
    S("fallback_wait_s", 0.0, "double", "lock-step: while passive, wait at most this long per sample (s); "
      "0 = one sample time", low=0.0, high=60.0),
    S("handshake_period_s", 0.1, "double", "re-send sample 0 this often (s) until the loop answers",
      low=1e-3, high=60.0),
    S("startup_timeout_s", 20.0, "double", "give up (run_aborted, exit code 3) if the graph is not "
      "connected within this long (s)", low=0.1, high=86400.0),
    S("free_run_rate_hz", 2000.0, "double", "lock-step uncontrolled/passive: samples per second of wall "
      "time (Hz)", low=1.0, high=1e7),
    S("stroke_limit_m", 0.0, "double", "the sliders' end stop (m): a slider reaching it stops there (impact "
      "counted, ERROR); 0 = the specimen's specimen.atmd.limits.stroke_m (none if it gives none), "
      ".inf = no end stop", low=0.0),
    S("motor_force_limit_n", 0.0, "double", "the motors' force limit (N): the applied force is clamped so "
      "that u + kd·stroke + cd·v_rel stays within it (motor_saturated_samples); 0 = the specimen's "
      "specimen.atmd.limits.motor_force_n (none if it gives none), .inf = none", low=0.0),
    S("inject_command_delay_samples", 0, "int", "fault injection (pcatmd faults): apply each ATMD's command "
      "this many samples late (a shift register; the passive TMD's command until it fills)",
      low=0, high=1000),
    S("result_file", "", "str", "write the measured time histories here at the end (.npz); '' = none"),
    S("exit_when_done", True, "bool", "exit linger_s after the record is played"),
    S("linger_s", 1.0, "double", "stay this long (s) after the run so reliable readers get the last "
      "samples", low=0.0, high=3600.0),
    S("run_id", "", "str", "run id in events and run metadata; '' = generated (<case>-<UTC time>-<hex>)"),
    S("campaign", "", "str", "experiment / campaign id stored in the run metadata ('' = none): give two "
      "runs of one experiment the same one"),
    S("metadata_json", "", "str", "run metadata (pcatmd_msgs_json run_metadata) to publish instead of "
      "the one built from these parameters (the launcher passes its own)"),
    S("wait_subscribers", [], "str[]", "before sample 0 wait until each 'topic:N' (relative name) has N "
      "subscribers, e.g. ['floor3/acceleration:2', 'structure/response:1']"),
    S("clock_period_s", 0.01, "double", "lock-step: sim time between two /clock messages (s); 0 = every "
      "sample. The other nodes' clocks (their /diagnostics stamps, the recorder's receive times) "
      "advance in these steps", low=0.0, high=3600.0),
    S("preflight_samples", 0, "int", "real time, pca_atmd: before sample 0, send this many zero samples one "
      "at a time, each once the previous one is answered (the running graph's lock-step round trip), and "
      "refuse to start (run_aborted, exit code 3) when the round trip's p99 exceeds preflight_fraction of "
      "Δt; 0 = no pre-flight", low=0, high=100000),
    S("preflight_fraction", 0.6, "double", "real time: the share of the sample period the pre-flight's p99 "
      "round trip may take", low=1e-3, high=1.0),
    S("start_delay_s", 0.0, "double", "extra wait (s) once the graph looks connected (readers of other "
      "nodes' topics may match a moment later)", low=0.0, high=3600.0),
)

#: The plant node's parameters as one object, a field per spec of :data:`PARAMS` (read once at
#: start, :func:`pcatmd_control.nodes.parameters.spec_dataclass`).
PlantParameters = prm.spec_dataclass(
    "PlantParameters", PARAMS, "The plant node's parameters, read once at start (units in each "
    "description).")

#: Lock-step: how often (s) a late command's wait looks again at its writer's liveliness.
LATE_POLL_S = 0.01
#: How often (s) the plant looks for a command writer its leased reader does not match.
OPEN_READER_POLL_S = 0.5
#: A command stamp this many samples old is forgotten (its latency can no longer be measured).
KEEP_SENT = 400
#: Real-time pre-flight: a zero sample not answered within this long (s) counts as unanswered.
PREFLIGHT_ANSWER_S = 0.5


def load_ground_accel(record_file: str, record: str, pga_gal: float, dt: float):
    """(ẍg in m/s² at ``dt``, the loaded GroundMotion or None): from ``record_file`` (``.npy``, or
    text with one value per line) if given, else :func:`pcatmd_sim.ground_motions.load_record`."""
    gm = None
    if record_file:
        p = Path(record_file)
        try:
            xg = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, ndmin=1)
        except (OSError, ValueError) as err:
            raise ConfigError(f"record_file: cannot read {p} ({err})") from None
    else:
        if not record:
            raise ConfigError("record: give a record name (-p record:=el_centro) or record_file")
        from pcatmd_sim.ground_motions import load_record

        gm = load_record(record, pga_gal=pga_gal if pga_gal > 0 else None, dt=dt)
        xg = gm.accel
    xg = np.asarray(xg, dtype=float).ravel()
    if xg.size < 2 or not np.all(np.isfinite(xg)):
        raise ConfigError("record_file: needs >= 2 finite samples (m/s²)")
    return xg, gm


def atmd_namespace(name: str) -> str:
    """The topic namespace of a list-form ATMD ``name``, relative to the run's: ``atmd_<name>``
    (``/pcatmd/atmd_floor8/...``, :mod:`pcatmd_control.graph.topic_names`). Its node set runs there;
    one-ATMD configs have none."""
    from pcatmd_control.graph.topic_names import atmd_namespace as ns

    return ns(name)


class PlantNode(PcatmdNode):
    PARAMS = PARAMS

    def __init__(self, **kwargs) -> None:
        super().__init__("plant_node", **kwargs)
        self.params = c = PlantParameters.from_node(self)
        from pcatmd_control.config.specimen import is_list_form

        # A config listing its ATMDs (specimen.atmds) runs one node set per ATMD, each in its own
        # namespace atmd_<name>: the plant publishes each ATMD's topics there and takes each
        # ATMD's command from there. A one-ATMD config keeps the documented names (docs/topics.md).
        self.list_form = is_list_form(self.flat_parameters())
        ms = self.every_atmd_specimen()
        spec = ms if self.list_form else self.specimen()
        self.spec = spec
        self.dt = spec.dt
        self._period_ns = round(spec.dt * 1e9)
        self.case = c.case
        self.actuator = c.actuator
        self.clock_mode = c.clock
        self.lockstep = self.clock_mode == "lockstep"
        xg, gm = load_ground_accel(c.record_file, c.record, c.pga_gal, self.dt)
        duration = c.duration_s
        # The whole record's length, for the run metadata: a run cut by duration_s must say it
        # played part of a longer record (the analysis warns it is not comparable with Table 5).
        self._record_samples = int(xg.size)
        if duration > 0:
            xg = xg[: max(2, round(duration / self.dt))]
        seed = c.noise_seed
        std = c.noise_std
        self.m = m = ms.n_atmds
        self.names = tuple(ms.names)
        self.floors = tuple(int(f) for f in ms.floors)
        # ATMD i's accelerometer gets seed + i (pcatmd_sim.plant.offline): ATMD 0 the run's.
        noise = np.column_stack([accelerometer_noise(xg.size, std, None if seed < 0 else seed + i)
                                 for i in range(m)])
        friction = None
        if c.friction:
            friction = Friction(c.friction_coulomb_n, c.friction_viscous_n_s_per_m)
        servo = ServoLoop(c.servo_bandwidth_hz, c.servo_integral_hz, c.servo_substeps)
        stop, motor = c.stroke_limit_m, c.motor_force_limit_n
        self.plant = ShakingTablePlant(spec, xg, self.case, self.actuator, noise, friction,
                                       c.quantize, servo, stop or None, motor or None)
        self.stamp_tolerance_ns = round(c.command_stamp_tolerance_s * 1e9)
        self.command_timeout = c.command_timeout_s
        self.stall_timeout = c.stall_timeout_s
        self.liveliness = c.command_liveliness_s
        if 0 < self.liveliness < COMMAND_LIVELINESS_S:
            raise ConfigError(f"command_liveliness_s: {self.liveliness:g} would match no pcatmd controller "
                              f"(they offer {COMMAND_LIVELINESS_S:g} s): give 0 or at least that")
        self.startup_timeout = c.startup_timeout_s
        self.handshake_period = c.handshake_period_s
        self.fallback_wait = c.fallback_wait_s or self.dt
        self.free_rate = c.free_run_rate_hz
        self.stroke_limit = math.inf if self.plant.end_stop is None else self.plant.end_stop.limit_m[0]
        self._delay = c.inject_command_delay_samples
        self._delayed: collections.deque = collections.deque()
        self._impacts = [0] * m
        self.result_file = c.result_file
        self.exit_when_done = c.exit_when_done
        self.linger = c.linger_s
        self.wait_subscribers = _parse_wait(c.wait_subscribers)
        # Extra wait after the graph looks connected (s): the plant sees its own matches only, and
        # a recorder's readers of the controllers' topics may be matched a moment later.
        self.start_delay = c.start_delay_s
        self.preflight_samples = c.preflight_samples
        self.preflight_fraction = c.preflight_fraction
        self._pf: dict | None = None  # the running pre-flight: sent stamp, send time, latencies
        self._ready_at: float | None = None
        self.controlled = self.case == "pca_atmd"
        self.floor = self.floors[0]
        self.joint = f"atmd{self.floor}"
        self.joints = [f"atmd{f}" for f in self.floors]
        #: Topic prefix of each ATMD's topics ('' for a one-ATMD config).
        self.prefixes = [f"{atmd_namespace(n)}/" if self.list_form else "" for n in self.names]
        n = self.plant.n_samples
        N = self.plant.n_floors
        self.rec = {
            "t": np.arange(n) * self.dt, "ground_accel": xg.copy(), "measured_accel": np.zeros((n, m)),
            "floor_abs_accel": np.zeros((n, N)), "floor_disp": np.zeros((n, N)),
            "floor_vel": np.zeros((n, N)),
            "stroke": np.zeros((n, m)), "rel_velocity": np.zeros((n, m)), "command": np.full((n, m), np.nan),
            "applied_force": np.zeros((n, m)), "controlled": np.zeros((n, m), dtype=bool),
            "latency_s": np.full((n, m), np.nan), "v_ref": np.full((n, m), np.nan),
            "tracking_error": np.full((n, m), np.nan),
            # monotonic wall time (s) of each sample's first publish (the benchmark's segments)
            "sent_wall_s": np.full(n, np.nan),
        }
        #: Per-ATMD columns of ``rec`` (squeezed to one column for a one-ATMD config's result).
        self._per_atmd = ("measured_accel", "stroke", "rel_velocity", "command", "applied_force",
                          "controlled", "latency_s", "v_ref", "tracking_error")
        self.health = {"samples": 0, "n_samples": n, "passive_fallback_samples": 0, "fallback_events": 0,
                       "deadline_misses": 0, "skipped_periods": 0,
                       "late_commands": 0, "stale_commands_dropped": 0,
                       "retransmissions": 0, "realtime_ticks": 0, "stroke_limit_exceeded": 0,
                       "late_command_waits": 0,
                       "longest_command_wait_s": 0.0, "mode": "starting", "end_stop_impacts": 0,
                       "motor_saturated_samples": 0, "nonfinite_commands": 0,
                       # "none" for no limit: events carry finite numbers only.
                       "end_stop_m": _limit_text(self.stroke_limit),
                       "motor_force_limit_n": _limit_text(self.plant.motor_force_limit)}
        #: Per ATMD: its passive-fallback samples and events (several ATMDs: in the result's meta).
        self.atmd_health = [{"name": nm, "floor": f, "passive_fallback_samples": 0, "fallback_events": 0}
                            for nm, f in zip(self.names, self.floors, strict=True)]
        # Deep publisher history: a recorder that falls behind must not lose samples (lock-step:
        # as deep as the recorder's reader, qos.LOCKSTEP_PUBLISHER_DEPTH).
        qos = writer_qos(self.clock_mode)
        self.pub_ground = self.create_publisher(Imu, "ground/acceleration", qos)
        self.pub_accs = [self.create_publisher(Imu, run_topic("acceleration", f, p), qos)
                         for p, f in zip(self.prefixes, self.floors, strict=True)]
        self.pub_joints = [self.create_publisher(JointState, run_topic("joint_states", f, p), qos)
                           for p, f in zip(self.prefixes, self.floors, strict=True)]
        self.pub_acc, self.pub_joint = self.pub_accs[0], self.pub_joints[0]
        self.pub_truth = self.create_publisher(JointState, "structure/response", qos)
        self.pub_events = self.create_events_publisher()
        # Each ATMD's node set hears the run's events in its own namespace (no topic between sets).
        self.pub_atmd_events = ([self.create_events_publisher(p) for p in self.prefixes]
                                if self.list_form else [])
        self.pub_metadata = self.create_run_metadata_publisher()
        # /clock as rclcpp's ClockQoS: keep the newest, best effort (the subscribers' TimeSource asks
        # for that); lock-step only -- in real time the node clocks are the system clock.
        self.pub_clock = None
        self._clock_claim: Any = None
        if self.lockstep:
            # One /clock per domain: a second plant started by hand on this host is refused here,
            # in one line, before it publishes (run_claim: a flock, race-free); one on another
            # host is seen on the graph while waiting for it (_second_clock).
            from pcatmd_sim.experiment.run_claim import claim_clock

            self._clock_claim = claim_clock()
            self.pub_clock = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                                            reliability=ReliabilityPolicy.BEST_EFFORT))
        self._own = {"ground/acceleration": self.pub_ground, "structure/response": self.pub_truth,
                     EVENTS_TOPIC: self.pub_events}
        for i, p in enumerate(self.prefixes):
            self._own[run_topic("acceleration", self.floors[i], p)] = self.pub_accs[i]
            self._own[run_topic("joint_states", self.floors[i], p)] = self.pub_joints[i]
            if self.list_form:
                self._own[f"{p}{EVENTS_TOPIC}"] = self.pub_atmd_events[i]
        cmd_key = "force_command" if self.actuator == "force" else "velocity_reference"
        self._cmd_index = 2 if self.actuator == "force" else 1  # effort | velocity of the JointState
        # Each command writer's liveliness (lock-step: a late command of a live writer is waited
        # for, a gone writer's ATMD goes passive at once): alive / not-alive writers per ATMD.
        self._alive = [0] * m
        self._not_alive = [0] * m
        # The leased command reader asks the liveliness pcatmd's writers offer: their liveliness
        # is the lock-step fast path (a dead writer is seen within its lease, a late one is waited
        # for). It matches no writer offering a longer lease or none (ros2 topic pub, ros2_control,
        # a replayed bag), and a reader asking none gets no liveliness events at all -- so once
        # such a writer is on the graph an open reader asking none is added for it; its messages
        # count only while no leased writer is matched (it receives those writers' commands too).
        # A graph of pcatmd writers only keeps one reader per command topic.
        self._leased_writers = [0] * m  # writers matched on the leased reader, per ATMD
        self.cmd_subs = [
            self.create_subscription(
                JointState, run_topic(cmd_key, self.floors[i], p), lambda raw, i=i: self._on_command(raw, i),
                with_liveliness(self.reader_qos(), self.liveliness), raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    liveliness=lambda info, i=i: self._on_liveliness(info, i),
                    incompatible_qos=lambda info, i=i: self._on_incompatible(info, i, leased=True),
                    matched=lambda info, i=i: self._on_matched(info, i)))
            for i, p in enumerate(self.prefixes)] if self.liveliness > 0 else []
        self.cmd_topics = [self.resolve_topic_name(run_topic(cmd_key, f, p))
                           for p, f in zip(self.prefixes, self.floors, strict=True)]
        self.open_subs: list[Any] = [None] * m
        if self.liveliness > 0:
            self._open_timer = self.create_steady_timer(OPEN_READER_POLL_S, self._look_for_open_writers)
        else:
            for i in range(m):
                self._add_open_reader(i)
        self.rejects = RejectCounter(self.get_logger(), "command")
        # The loop's messages as CDR bytes (imu_cdr, joint_state_cdr): building Python messages was
        # the plant's largest per-sample cost.
        self._acc_cdrs = [ImuWriter(f"floor{f}") for f in self.floors]
        self._ground_cdr = ImuWriter("table")
        self._joint_cdrs = [JointStateWriter([j], 1, 1, 1) for j in self.joints]
        names = [f"floor{i}" for i in range(1, N + 1)] + self.joints
        self._truth_cdr = JointStateWriter(names, N + m, N + m, N + m)
        self._sent: dict[int, tuple[int, float]] = {}  # stamp (ns) -> (k, monotonic send time)
        self._sent_order: collections.deque[int] = collections.deque()
        self._cmd: list[float | None] = [None] * m  # lock-step: each ATMD's command for sample k
        self._fb = [False] * m  # each ATMD on the passive fallback
        self._latest: list[tuple[int, float] | None] = [None] * m  # (k, value), real time
        self._latest_wall = [-math.inf] * m
        self._sample_wall = 0.0  # lock-step: when the current sample was published (monotonic)
        self._late_wait = False  # lock-step: waiting past command_timeout_s for a live writer
        self._state = "waiting_graph"
        self._t0 = time.monotonic()
        self._deadline = math.inf
        self._current: object = None
        self._start_wall = 0.0
        self._handshake_until: float | None = None
        self.run_id = c.run_id or new_run_id(self.case)
        self.metadata = self._metadata(gm, xg, seed, std)
        self.pub_metadata.publish(String(data=self.metadata))
        self._now_ns = 0  # stamp of the newest sample (ns)
        self._last_sample_ns = 0  # stamp of the newest sample played (ns), not a re-send
        self._clock_every = max(1, round(c.clock_period_s / self.dt))
        if self.lockstep:
            # The plant is the sim clock: its own stamps are sim time, so it does not listen to the
            # /clock it publishes (with use_sim_time that would be a DDS round trip per sample).
            self.share_clock_of(self)
        self._timer = self.create_steady_timer(0.005 if self.lockstep else self.dt, self._tick)
        self.set_status(OK, "waiting for the graph")

    @property
    def _fallback(self) -> bool:
        """Any ATMD on the passive fallback (the one-ATMD plant's flag)."""
        return any(self._fb)

    # --- run metadata -----------------------------------------------------------------------
    def _metadata(self, gm, xg: np.ndarray, seed: int, std: float) -> str:
        """The run metadata JSON: ``metadata_json`` if given (validated), else built from the
        parameters (what a hand-written ``ros2 run`` script ran)."""
        given = self.params.metadata_json
        if given:
            try:
                md = decode(given, "run_metadata")
            except SchemaError as err:
                raise ConfigError(f"metadata_json: {err}") from None
            self.run_id = md["run_id"]
            return given
        record_key = self.params.record or Path(self.params.record_file).stem
        pga = float(gm.pga_gal) if gm is not None and hasattr(gm, "pga_gal") else \
            self.params.pga_gal or float(np.max(np.abs(xg))) * 100.0  # m/s² -> gal
        if not pga > 0:
            raise ConfigError("record_file: the record is all zeros (PGA 0): nothing to play")
        # What this plant runs, as the launcher records it (single_run.run_metadata): the locked
        # slider of the uncontrolled case has neither friction nor an encoder.
        friction = quantize = None
        if self.case != "uncontrolled" and self.params.friction:
            f = self.plant.friction
            friction = {"coulomb_n": f.coulomb_n, "viscous_n_s_per_m": f.viscous_n_s_per_m,
                        "smoothing_m_per_s": f.smoothing_m_per_s}
        if self.case != "uncontrolled" and self.params.quantize:
            quantize = {"resolution_m": ENCODER_RESOLUTION_M}
        gains = None
        atmds = None
        if self.list_form:
            # Each node set's gains are its own run parameters: the config's gains.<name> if any.
            cfg = getattr(self.spec, "atmd_gains", None)
            atmds = [{"name": nm, "floor": f, "namespace": atmd_namespace(nm),
                      "gains": None if not self.controlled or cfg is None else
                      {"Ga": float(cfg[i].Ga), "ga": float(cfg[i].ga)},
                      "filter": {"sos": self.spec.entries[i].filter.sos.tolist()}}
                     for i, (nm, f) in enumerate(zip(self.names, self.floors, strict=True))]
        elif self.controlled:
            gains = {"Ga": float(self.p("gains.Ga")), "ga": float(self.p("gains.ga"))}
        md = run_metadata(
            run_id=self.run_id, specimen_name=self.spec.name,
            specimen_parameters=self.flat_parameters(("specimen.",)) if self.list_form else
            self.flat_parameters(),
            record_key=getattr(gm, "name", None) or record_key,
            substitute_for=getattr(gm, "substitute_for", None), provenance=getattr(gm, "provenance", None),
            pga_gal=pga, case=self.case, gains=gains, filter_sos=self.spec.filter.sos.tolist(),
            clock=self.clock_mode, actuator=self.actuator,
            noise=None if seed < 0 else {"seed": seed, "std": std}, dt_s=self.dt,
            duration_s=self._record_samples * self.dt, played_duration_s=xg.size * self.dt,
            friction=friction, quantize=quantize, specimen_limits=self.spec.limits.as_dict(),
            campaign=self.params.campaign or None, atmds=atmds)
        return encode(md, "run_metadata")

    # --- start ----------------------------------------------------------------------------
    def _graph_ready(self) -> bool:
        for topic, count in self.wait_subscribers:
            pub = self._own.get(topic)
            # Our own topics: matched readers; others (the controllers' outputs a recorder takes):
            # readers on the graph, under the name a remap may have given the topic.
            have = pub.get_subscription_count() if pub is not None else \
                self.count_subscribers(self.resolve_topic_name(topic))
            if have < count:
                return False
        return True

    def destroy_node(self) -> None:
        """Destroy the node and give up its claim on the domain's ``/clock`` (a composed run
        builds plants one after another in one process)."""
        claim, self._clock_claim = getattr(self, "_clock_claim", None), None
        if claim is not None:
            claim.release()
        super().destroy_node()

    def _second_clock(self) -> bool:
        """Lock-step, before sample 0: another live ``/clock`` publisher on the graph (a plant of
        another host) is one error line and exit 2."""
        if self.pub_clock is None or self.count_publishers("/clock") <= 1:
            return False
        # A stale entry can stay on the graph for a lease (10 s): look it up at most 4 times a second.
        now = time.monotonic()
        if now < getattr(self, "_clock_look_at", 0.0):
            return False
        self._clock_look_at = now + 0.25
        from pcatmd_sim.experiment.graph_check import other_clock_publishers
        from pcatmd_sim.experiment.run_claim import domain_id

        others = other_clock_publishers(self)
        if not others:
            return False
        self.get_logger().error(
            f"/clock of ROS_DOMAIN_ID {domain_id()} is already published by {', '.join(others)}: a second "
            "lock-step run would share it; use another ROS_DOMAIN_ID or -p clock:=realtime")
        self.exit_code = 2
        self._state = "done"
        self._deadline = time.monotonic()
        return True

    def _tick(self) -> None:
        now = time.monotonic()
        if self._state == "waiting_graph":
            if self._second_clock():
                return
            if self._ready_at is None and self._graph_ready():
                self._ready_at = now
            if self._ready_at is not None and now - self._ready_at >= self.start_delay:
                if not self.lockstep and self.controlled and self.preflight_samples > 0:
                    self._preflight_begin(now)
                else:
                    self._start(now)
            elif now - self._t0 > self.startup_timeout:
                self._abort(f"graph not connected within {self.startup_timeout:g} s: "
                            f"{[f'{t}:{c}' for t, c in self.wait_subscribers]}")
            return
        if self._state == "done":
            if now > self._deadline:
                self.finished = True
            return
        if self._state == "preflight":
            self._preflight_tick(now)
            return
        if self.lockstep:
            self._lockstep_tick(now)
        else:
            # Every tick of the dt-period steady timer while running, counted: real time takes at
            # most one sample per tick, so a run of n samples needs at least n - 1 of them.
            self.health["realtime_ticks"] += 1
            self._realtime_tick(now)

    def _start(self, now: float) -> None:
        self._state = "running"
        self._start_wall = now
        self.health["mode"] = "controlled" if self.controlled else self.case
        self._event("run_started", sim_time_s=0.0)
        self.get_logger().info(f"graph connected after {now - self._t0:.2f} s: "
                               f"starting {self.plant.n_samples} samples")
        self.set_status(OK, f"running {self.case} ({self.clock_mode}, {self.actuator})")
        if self.lockstep:
            self._publish_sample()
            self._deadline = now + (self.handshake_period if self.controlled else math.inf)

    # --- lock-step ------------------------------------------------------------------------
    def _lockstep_tick(self, now: float) -> None:
        if not self.controlled:
            target = int((now - self._start_wall) * self.free_rate)
            while self._state == "running" and self.plant.k < target:
                self._advance(self._passive_all(), [False] * self.m)
            return
        if now < self._deadline:
            return
        k = self.plant.k
        if k == 0 and self.health["fallback_events"] == 0 and now - self._start_wall < self.startup_timeout:
            # Handshake: endpoints may still be matching; re-send sample 0 (answered from caches).
            self.health["retransmissions"] += 1
            self._publish_sample(resend=True)
            self._deadline = now + self.handshake_period
            return
        waited = now - self._sample_wall
        late = [i for i in range(self.m) if self._cmd[i] is None and not self._fb[i]]
        if any(self.writer_alive(i) for i in late) and waited < self.stall_timeout:
            # Lock-step runs on sim time: a command that is late on the wall clock (a stalled
            # machine, GC, a slow send) is waited for while its writer is alive, so the wall clock
            # never changes the result; only a writer that is gone drops its ATMD to passive.
            if not self._late_wait:
                self._late_wait = True
                self.health["late_command_waits"] += 1
                self.get_logger().warning(f"waiting for the late command of t={k * self.dt:.3f} s "
                                          f"({waited:.2f} s so far): its writer is alive")
                self.set_status(WARN, "waiting for a late command: its writer is alive")
            self._deadline = now + LATE_POLL_S
            return
        for i in late:  # only these ATMDs go passive: the others keep controlling
            if self.writer_alive(i):
                why = (f"no command for t={k * self.dt:.3f} s within stall_timeout_s = "
                       f"{self.stall_timeout:g} s, its writer alive")
            else:
                why = f"no command for t={k * self.dt:.3f} s and {self._gone(i)}"
            self._enter_fallback(why, i)
        self._advance_lockstep()

    def writer_alive(self, i: int = 0) -> bool:
        """Whether ATMD ``i``'s command writer is known to be still there: matched on the leased
        reader (pcatmd's own writers) and its liveliness not lost (a writer not yet asserted counts
        as alive). A writer offering no lease (``ros2 topic pub``, ros2_control, a replayed bag)
        cannot say it is alive: for it the command timeout decides."""
        if not self.cmd_subs or self.cmd_subs[i].get_publisher_count() == 0:
            return False
        return self._alive[i] > 0 or self._not_alive[i] == 0

    def _on_matched(self, info, i: int) -> None:
        self._leased_writers[i] = int(info.current_count)

    def _add_open_reader(self, i: int) -> None:
        """The open reader of ATMD ``i``'s command topic (asks no lease: any writer matches)."""
        if self.open_subs[i] is not None:
            return
        self.open_subs[i] = self.create_loop_subscription(
            JointState, self.cmd_topics[i], lambda raw, i=i: self._on_open_command(raw, i),
            on_incompatible=lambda info, i=i: self._on_incompatible(info, i))
        if self.liveliness > 0:
            self.get_logger().info(
                f"{self.cmd_topics[i]}: a command writer offering no liveliness lease <= "
                f"{self.liveliness:g} s is on the graph: its commands are taken too (while no pcatmd "
                f"writer is matched); for it command_timeout_s = {self.command_timeout:g} s decides")

    def _look_for_open_writers(self) -> None:
        """Add the open reader of an ATMD whose command topic has a writer the leased reader does
        not match (no lease, or a longer one); stop looking once every ATMD has one."""
        for i, topic in enumerate(self.cmd_topics):
            if self.open_subs[i] is not None:
                continue
            try:
                infos = self.get_publishers_info_by_topic(topic)
            except Exception:  # a graph query that fails: look again at the next tick
                continue
            if any(info.qos_profile.liveliness_lease_duration.nanoseconds > self.liveliness * 1e9
                   or info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for info in infos):
                self._add_open_reader(i)
        if all(sub is not None for sub in self.open_subs):
            self._open_timer.cancel()

    def _on_open_command(self, raw: bytes, i: int) -> None:
        """A command on the open reader: taken only while no leased writer is matched (else it is
        the copy of a leased writer's command, which the leased reader takes)."""
        if self._leased_writers[i] == 0:
            self._on_command(raw, i)

    def _gone(self, i: int) -> str:
        topic = self.cmd_topics[i]
        if self.count_publishers(topic) == 0:
            return f"its writer is gone (no publisher on {topic})"
        if not self.cmd_subs or self.cmd_subs[i].get_publisher_count() == 0:
            return (f"its writer offers no liveliness lease (command_timeout_s = {self.command_timeout:g} s "
                    "decides)")
        return (f"its writer is gone (liveliness lost: nothing from it for its lease, "
                f"command_liveliness_s = {self.liveliness:g} s)")

    def _on_liveliness(self, info, i: int) -> None:
        self._alive[i], self._not_alive[i] = int(info.alive_count), int(info.not_alive_count)

    def _on_incompatible(self, info, i: int, leased: bool = False) -> None:
        if leased:
            # A writer offering no lease (or best effort): the open reader takes it, or says why not.
            self._add_open_reader(i)
            return
        self.health["incompatible_command_writers"] = self.health.get("incompatible_command_writers", 0) + 1
        hint = ("a best-effort writer needs the plant's -p sensor_qos:=auto or best_effort"
                if info.last_policy_kind.name.endswith("RELIABILITY") else "see docs/topics.md (QoS)")
        self.get_logger().warning(
            f"a publisher on {self.cmd_topics[i]} is not matched: incompatible QoS "
            f"({info.last_policy_kind.name}); {hint}")

    def _advance_lockstep(self) -> None:
        """Sample k with every ATMD's command, the passive TMD's for an ATMD without one."""
        if any(c is not None for c in self._cmd):
            waited = time.monotonic() - self._sample_wall
            self.health["longest_command_wait_s"] = max(self.health["longest_command_wait_s"], waited)
        if self._late_wait:
            self._late_wait = False
            if not any(self._fb):
                self.get_logger().info("the late command came: lock-step goes on")
                self.set_status(OK, "the late command came: lock-step goes on")
        commands = [c if c is not None else self._passive(i) for i, c in enumerate(self._cmd)]
        self._advance(commands, [c is not None for c in self._cmd])
        if self._state == "running":
            # Wait the command timeout for the next sample, or only fallback_wait when every ATMD
            # is on the fallback (no controller is answering).
            wait = self.fallback_wait if all(self._fb) else self.command_timeout
            self._deadline = time.monotonic() + wait

    # --- real-time pre-flight ------------------------------------------------------------
    def _preflight_begin(self, now: float) -> None:
        """Real time, before sample 0: zero samples one at a time (nothing moves: a zero input
        leaves the filter and controller states at zero), each sent once the previous one was
        answered by every ATMD; the first is re-sent every handshake period until answered."""
        self._state = "preflight"
        self._pf = {"ns": None, "sent": 0.0, "answers": 0, "lat": [], "warm": False}
        self.set_status(OK, f"pre-flight: {self.preflight_samples} lock-step round trips")
        self._preflight_send(now)

    def _preflight_send(self, now: float) -> None:
        pf = self._pf
        assert pf is not None
        ns = self.get_clock().now().nanoseconds
        sec, nsec = ns // 1_000_000_000, ns % 1_000_000_000
        pf.update(ns=ns, sent=now, answers=0, got=[False] * self.m)
        for i in range(self.m):
            self.pub_accs[i].publish(self._acc_cdrs[i].bytes(sec, nsec, 0.0))
            self.pub_joints[i].publish(self._joint_cdrs[i].bytes(sec, nsec, (0.0,), (0.0,), (0.0,)))

    def _preflight_answer(self, ns: int, i: int, now: float) -> None:
        pf = self._pf
        if pf is None or ns != pf["ns"] or pf["got"][i]:
            return
        pf["got"][i] = True
        if not all(pf["got"]):
            return
        if pf["warm"]:
            self._preflight_count(now - pf["sent"], now)
            return
        pf["warm"] = True  # the first answer proves the graph is matched: it is not counted
        self._preflight_send(now)

    def _preflight_count(self, latency_s: float, now: float) -> None:
        """One pre-flight round trip (s; inf = unanswered): the next zero sample, or the decision
        once ``preflight_samples`` are in."""
        pf = self._pf
        assert pf is not None
        pf["lat"].append(latency_s)
        if len(pf["lat"]) >= self.preflight_samples:
            self._preflight_end(now)
        else:
            self._preflight_send(now)

    def _preflight_tick(self, now: float) -> None:
        pf = self._pf
        assert pf is not None
        if not pf["warm"]:
            if now - self._ready_at > self.startup_timeout:  # type: ignore[operator]
                self._abort(f"pre-flight: the loop never answered a sample within {self.startup_timeout:g} s")
            elif now - pf["sent"] >= self.handshake_period:
                self._preflight_send(now)
            return
        if now - pf["sent"] > PREFLIGHT_ANSWER_S:
            self._preflight_count(math.inf, now)  # unanswered (dropped as stale by a node, or lost)

    def _preflight_end(self, now: float) -> None:
        from pcatmd_sim.experiment.preflight import decide, round_trips, unanswered

        pf = self._pf
        assert pf is not None
        self._pf = None
        lat = np.asarray(pf["lat"])
        p50, p99, n = round_trips(lat, warmup=0)
        procs = 1 + self.m * (2 + int(self.actuator == "servo_velocity"))
        verdict = decide(p50, p99, self.dt, self.preflight_fraction, samples=n, launch="hand-started",
                         processes=procs, unanswered=unanswered(lat, warmup=0))
        self.health["preflight"] = verdict.as_dict()
        if not verdict.ok:
            self._abort(verdict.line.replace(" (--no-preflight runs anyway)",
                                             " (preflight_samples:=0 runs anyway)"))
            return
        self.get_logger().info(verdict.line)
        self._start(now)

    def _reject(self, reason: str, why: str) -> None:
        """Count a command that is not applied; past a rate, one log line with ``why``."""
        self.rejects.reject(reason, why)
        self.health["rejected_commands"] = self.rejects.total
        self.health["rejected_command_reasons"] = dict(self.rejects.counts)

    def _on_command(self, raw: bytes, i: int = 0) -> None:
        sec, nsec, *fields = joint_state_sample(raw)
        if self._state == "preflight":
            self._preflight_answer(sec * 1_000_000_000 + nsec, i, time.monotonic())
            return
        values = fields[self._cmd_index]
        topic = self.cmd_topics[i]
        field = "effort" if self._cmd_index == 2 else "velocity"
        if self._state != "running":
            self._reject("not_running", f"commands on {topic} arrive while the plant is not running "
                                        f"({self._state}): ignored")
            return
        if not values:
            self._reject("no_value", f"commands on {topic} carry no {field} (actuator {self.actuator} "
                                     f"takes JointState.{field}[0])")
            return
        if not math.isfinite(values[0]):
            # A writer gone wild: never applied, and the held command is dropped, so the ATMD runs
            # as the passive TMD until a finite command answers a sample again.
            self.health["nonfinite_commands"] += 1
            if self.health["nonfinite_commands"] == 1:
                self.get_logger().error(f"non-finite command ({values[0]}) on {topic}: ignored, the ATMD "
                                        "runs passive until finite commands come")
            self._reject("non_finite", f"commands on {topic} carry a non-finite {field}")
            if not self.lockstep:
                self._latest[i] = None
            return
        ns = sec * 1_000_000_000 + nsec
        sent = self._sent.get(ns)
        if sent is None and not self.lockstep and self._now_ns in self._sent \
                and within(ns, self._now_ns, self.stamp_tolerance_ns):
            sent = (self.plant.k, self._sent[self._now_ns][1])  # a third-party writer's own stamp
        if sent is None:  # not a stamp of this run's recent samples
            self.health["late_commands"] += 1
            if self.lockstep:
                self._reject("stamp_not_a_sample", f"commands on {topic} are stamped {ns * 1e-9:.3f} s, not "
                             "with a sample's stamp: in lock-step a command answers the sample whose "
                             "stamp it carries (the plant's /clock time)")
            else:
                self._reject("stamp_outside_tolerance", f"commands on {topic} are stamped "
                             f"{(ns - self._now_ns) * 1e-9:+.3f} s from the current sample, beyond "
                             f"command_stamp_tolerance_s = {self.stamp_tolerance_ns * 1e-9:g} s (is the "
                             "writer's clock the plant's?)")
            return
        k, t_sent = sent
        now = time.monotonic()
        if k < self.plant.n_samples and math.isnan(self.rec["latency_s"][k, i]):
            self.rec["latency_s"][k, i] = now - t_sent
        if not self.lockstep:
            if now - t_sent > self.dt:
                # Older than one period: it would be applied late; the tick counts the miss.
                self.health["stale_commands_dropped"] += 1
                self._reject("stale", f"commands on {topic} arrive more than one sample time after "
                                      "their sample: dropped")
                return
            self._latest[i], self._latest_wall[i] = (k, float(values[0])), now
            return
        if not self.controlled:
            self._reject("uncontrolled_case", f"commands on {topic} while the case is {self.case}: ignored")
            return
        if k != self.plant.k:
            self.health["late_commands"] += 1
            if k > 0:  # (the loop's cached answers to the handshake's re-sends of sample 0 are expected)
                self._reject("late", f"commands on {topic} answer an earlier sample than the current one")
            return
        self._cmd[i] = float(values[0])
        if self._fb[i]:
            self._leave_fallback(i)
        if all(c is not None for c in self._cmd):
            self._advance_lockstep()
        elif all(c is not None or fb for c, fb in zip(self._cmd, self._fb, strict=True)):
            # Only ATMDs on the fallback are missing: wait for them at most fallback_wait.
            self._deadline = min(self._deadline, now + self.fallback_wait)

    # --- real time ------------------------------------------------------------------------
    def _realtime_tick(self, now: float) -> None:
        if self.health["samples"] == 0:
            self._publish_sample()
            self._handshake_until = now + self.handshake_period
            return
        if self.controlled and self._handshake_until is not None:
            # Wall-clock ticks start once the loop has answered sample 0 end to end (a node still
            # starting up would otherwise answer the first samples from a backlog, late).
            if all(lt is not None and lt[0] == 0 for lt in self._latest):
                self._handshake_until = None
                self._start_wall = now
            elif now - self._start_wall > self.startup_timeout:
                self._handshake_until = None
            else:
                if now >= self._handshake_until:
                    # A fresh stamp: the loop drops samples older than one period.
                    self.health["retransmissions"] += 1
                    self._publish_sample(resend=True)
                    self._handshake_until = now + self.handshake_period
                return
        k = self.plant.k  # the sample the command must answer
        if not self.controlled:
            self._advance(self._passive_all(), [False] * self.m)
            return
        commands: list[float] = []
        controlled: list[bool] = []
        for i in range(self.m):
            latest = self._latest[i]
            if latest is not None and latest[0] == k:
                if self._fb[i]:
                    self._leave_fallback(i)
                commands.append(latest[1])
                controlled.append(True)
                continue
            self.health["deadline_misses"] += 1
            if latest is not None and now - self._latest_wall[i] < self.command_timeout:
                commands.append(latest[1])  # the latest command, held
                controlled.append(True)
            else:
                self._enter_fallback(f"no command for {self.command_timeout:g} s", i)
                commands.append(self._passive(i))
                controlled.append(False)
        self._advance(commands, controlled)

    # --- stepping -------------------------------------------------------------------------
    def _passive(self, i: int = 0) -> float:
        return self.plant.passive_command(self._current, i)  # type: ignore[arg-type]

    def _passive_all(self) -> list[float]:
        return [self._passive(i) for i in range(self.m)]

    def _advance(self, commands: list[float], controlled: list[bool]) -> None:
        k = self.plant.k
        rec = self.rec
        for i in range(self.m):
            rec["command"][k, i] = commands[i]
            rec["controlled"][k, i] = controlled[i]
            if self.actuator == "servo_velocity":
                rec["v_ref"][k, i] = commands[i]
            if not controlled[i] and self.controlled:
                self.health["passive_fallback_samples"] += 1
                self.atmd_health[i]["passive_fallback_samples"] += 1
        if self._delay and self.controlled:
            # Injected delay: the command answering sample k acts at sample k + d.
            self._delayed.append(list(commands))
            commands = self._delayed.popleft() if len(self._delayed) > self._delay else self._passive_all()
        self.plant.advance(commands)
        self._cmd = [None] * self.m
        if self.plant.done:
            self._finish()
        else:
            self._publish_sample()

    def diagnostics_stamp(self):
        """Lock-step: the sim time of the newest sample (the time this plant puts on /clock)."""
        if self.lockstep:
            return Time(sec=self._now_ns // 1_000_000_000, nanosec=self._now_ns % 1_000_000_000)
        return super().diagnostics_stamp()

    def _stamp(self, k: int) -> int:
        """Stamp (ns) of sample k: k·Δt in lock-step (sim time), the node clock in real time."""
        return sample_ns(k, self.dt) if self.lockstep else self.get_clock().now().nanoseconds

    def _publish_sample(self, resend: bool = False) -> None:
        s = self.plant.sample() if not resend else self._current
        self._current = s
        k = s.k
        ns = self._stamp(k)
        self._now_ns = ns
        sec, nsec = ns // 1_000_000_000, ns % 1_000_000_000
        # Bytes patched into templates: publish() takes them as they are. The floor acceleration
        # goes out first: it starts the longest chain (filter -> controller), while
        # atmd/joint_states goes to the controller directly. The bookkeeping below runs while the
        # loop computes.
        self._sent[ns] = (k, time.monotonic())
        for i in range(self.m):
            self.pub_accs[i].publish(self._acc_cdrs[i].bytes(sec, nsec, float(s.measured_accels[i])))
            self.pub_joints[i].publish(self._joint_cdrs[i].bytes(
                sec, nsec, (float(s.strokes[i]),), (float(s.rel_velocities[i]),),
                (float(s.applied_forces[i]),)))
        self._sent_order.append(ns)
        if len(self._sent_order) > KEEP_SENT:
            self._sent.pop(self._sent_order.popleft(), None)
        if resend and self.lockstep:
            return
        if self.pub_clock is not None and k % self._clock_every == 0:
            self.pub_clock.publish(clock_bytes(sec, nsec))
        if resend:
            return
        if not self.lockstep and k >= 2:
            # Real time: Δt slots the tick left without a sample between k-1 and k (it came late);
            # from sample 1 on: the gap after sample 0 is the start handshake. The bag analysis
            # counts the same from the bag's stamps (pcatmd_control.graph.stamps).
            self.health["skipped_periods"] += periods_without_a_sample(ns - self._last_sample_ns, self.dt)
        self._last_sample_ns = ns
        self._sample_wall = time.monotonic()
        r = self.rec
        r["sent_wall_s"][k] = self._sample_wall
        r["measured_accel"][k] = s.measured_accels
        r["floor_abs_accel"][k] = s.floor_abs_accel
        r["floor_disp"][k] = s.floor_disp
        r["floor_vel"][k] = s.floor_vel
        r["stroke"][k] = s.true_strokes
        r["rel_velocity"][k] = s.true_rel_velocities
        r["applied_force"][k] = s.applied_forces
        if self.actuator == "servo_velocity" and k > 0:
            ok = np.isfinite(r["v_ref"][k - 1])
            r["tracking_error"][k, ok] = r["v_ref"][k - 1, ok] - s.true_rel_velocities[ok]
        self.health["samples"] = k + 1
        worst = float(np.max(np.abs(s.true_strokes)))
        if worst >= self.stroke_limit:
            self.health["stroke_limit_exceeded"] += 1
            self.health["stroke_peak_m"] = max(float(self.health.get("stroke_peak_m", 0.0)), worst)
            if "stroke_limit" not in self.conditions:
                i = int(np.argmax(np.abs(s.true_strokes)))
                who = f" ({self.names[i]})" if self.list_form else ""
                self.get_logger().warning(
                    f"stroke limit: {float(s.true_strokes[i]):.3f} m{who} at stroke_limit_m "
                    f"{self.stroke_limit:g} m at t={k * self.dt:.3f} s", throttle_duration_sec=1.0)
                self.set_condition("stroke_limit", WARN, "stroke at stroke_limit_m")
        elif "stroke_limit" in self.conditions:
            self.clear_condition("stroke_limit")
        stop = self.plant.end_stop
        if stop is not None:
            for i, n_imp in enumerate(stop.impacts):
                if n_imp != self._impacts[i]:
                    self._impacts[i] = n_imp
                    self.health["end_stop_impacts"] = sum(stop.impacts)
                    who = f" ({self.names[i]})" if self.list_form else ""
                    msg = (f"slider{who} hit its end stop at {self.stroke_limit:g} m, t={k * self.dt:.3f} s "
                           f"(impact {stop.max_impact_speed[i]:.3f} m/s at most)")
                    self.set_condition("end_stop", ERROR, msg)
                    if n_imp == 1:
                        self.get_logger().error(msg)
        self.health["motor_saturated_samples"] = int(self.plant.motor_saturated_samples.sum())
        # Topics nobody listens to are skipped (a recorder subscribes and gets them).
        if self.pub_ground.get_subscription_count():
            self.pub_ground.publish(self._ground_cdr.bytes(sec, nsec, s.ground_accel))
        if self.pub_truth.get_subscription_count():
            disp, vel, acc = s.floor_disp.tolist(), s.floor_vel.tolist(), s.floor_abs_accel.tolist()
            fs = [f - 1 for f in self.floors]
            self.pub_truth.publish(self._truth_cdr.bytes(
                sec, nsec, (*disp, *(disp[f] + float(x) for f, x in zip(fs, s.true_strokes, strict=True))),
                (*vel, *(vel[f] + float(v) for f, v in zip(fs, s.true_rel_velocities, strict=True))),
                (*acc, *([math.nan] * self.m))))

    def _enter_fallback(self, why: str, i: int = 0) -> None:
        if not self._fb[i]:
            self._fb[i] = True
            self.health["fallback_events"] += 1
            self.atmd_health[i]["fallback_events"] += 1
            self.health["mode"] = "passive_fallback"
            if self.list_form:
                why = f"{self.names[i]}: {why}"
            self.get_logger().error(f"passive TMD fallback: {why}")
            who = f" ({self.names[i]})" if self.list_form else ""
            self.set_status(ERROR, f"passive TMD fallback{who}")
            self._event("fallback_passive", reason=why, atmd=i)

    def _leave_fallback(self, i: int = 0) -> None:
        self._fb[i] = False
        who = f" ({self.names[i]})" if self.list_form else ""
        self.get_logger().info(f"control resumed{who}: its commands are back at sample {self.plant.k}")
        if any(self._fb):  # another ATMD is still passive: the status stays as it is
            self._event("control_resumed", atmd=i)
            return
        self.health["mode"] = "controlled"
        self.set_status(OK, "commands are back: control resumed")
        self._event("control_resumed", atmd=i)

    # --- end ------------------------------------------------------------------------------
    def _finish(self) -> None:
        self._state = "done"
        wall = time.monotonic() - self._start_wall
        n = self.plant.n_samples
        self.health["wall_time_s"] = wall
        self.health["steps_per_s"] = n / wall if wall > 0 else math.inf
        if self.result_file:
            self._write_result(wall)
        self.get_logger().info(f"finished {n} samples in {wall:.2f} s ({n / max(wall, 1e-9):.0f} steps/s), "
                               f"{self.health['retransmissions']} handshake re-sends")
        self._event("run_finished", sim_time_s=n * self.dt,
                    details={k: v for k, v in self.health.items() if isinstance(v, int | float | str)})
        self.set_status(OK if not self.health["fallback_events"] else WARN, "finished")
        self.publish_diagnostics(force=True)
        # Linger briefly so reliable subscribers (the recorder) get the last samples.
        self._deadline = time.monotonic() + self.linger if self.exit_when_done else math.inf

    def _write_result(self, wall: float) -> None:
        path = Path(self.result_file)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.health, case=self.case, actuator=self.actuator, clock=self.clock_mode, dt=self.dt,
                    **({} if self.plant.end_stop is None else self.plant.end_stop.summary()),
                    floor=self.floor, run_id=self.run_id)
        rec = dict(self.rec)
        if self.list_form:
            meta.update(floors=list(self.floors), atmds=self.atmd_health)
        else:  # one ATMD: one column, as the one-ATMD plant always wrote
            rec.update({k: rec[k][:, 0] for k in self._per_atmd})
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, meta=json.dumps(meta), **rec)
        tmp.replace(path)

    def _abort(self, reason: str) -> None:
        self._event("run_aborted", reason=reason)
        self.set_status(ERROR, reason)
        self.get_logger().error(reason)
        self.exit_code = 3
        self._state = "done"
        self._deadline = time.monotonic() + 0.2

    def _event(self, name: str, reason: str | None = None, sim_time_s: float | None = None,
               details: dict | None = None, atmd: int | None = None) -> None:
        """Publish an event on the run's ``experiment/events``; with several ATMDs also in each
        ATMD's namespace (its node set ends on ``run_finished`` there), an ATMD's own event (its
        fallback) only in its namespace, named in ``details.atmd``."""
        if self.list_form and atmd is not None:
            details = dict(details or {}, atmd=self.names[atmd], floor=self.floors[atmd])
        text = event(name, self.run_id, reason=reason, sim_time_s=sim_time_s, source="plant_node",
                     details=details)
        msg = String(data=text)
        self.pub_events.publish(msg)
        for i, pub in enumerate(self.pub_atmd_events):
            if atmd is None or atmd == i:
                pub.publish(msg)


def _limit_text(x: float) -> float | str:
    return x if math.isfinite(x) else "none"


def _parse_wait(items) -> list[tuple[str, int]]:
    out = []
    for item in items or []:
        item = str(item).strip()
        if not item:
            continue
        topic, _, count = item.rpartition(":")
        try:
            out.append((topic, int(count)))
        except ValueError:
            raise ConfigError(f"wait_subscribers: expected 'topic:N', got {item!r}") from None
    return out


def main(args: list[str] | None = None) -> int:
    try:
        return spin_node(PlantNode, args)
    except PcatmdError as err:  # pragma: no cover - spin_node already reports these
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
