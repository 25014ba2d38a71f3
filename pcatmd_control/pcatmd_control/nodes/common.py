"""What every pcatmd node shares: parameters, names, QoS, time, /diagnostics, liveness, run end, and
the Jazzy-safe main.

Nodes are thin: each wraps one pure object (IirFilter, PhaseControlLaw, VelocityPredictor,
ShakingTablePlant) and this module holds the ROS plumbing they have in common.

Names (ROS conventions): a node's name is its executable's name and every topic is a *relative*
name, resolved in the node's namespace, so ``--ros-args -r __ns:=/lab2`` moves a node and its
topics together and ``-r floor3/acceleration:=/imu/data`` remaps one topic. Only ``/diagnostics``
and ``/clock`` are absolute (the ROS-wide conventions).

Time: the node clock (``get_clock()``) stamps /diagnostics, the recorder's receive times and, in
real time, the plant's samples; it is ROS time, i.e. sim time from ``/clock`` with
``use_sim_time:=true`` (lock-step: the plant publishes ``/clock``). Timers that keep a node alive
(diagnostics beat, liveness, deadlines) run on the *steady* clock, so they tick whether or not
sim time moves -- a loop whose plant stopped is still reported.

Parameters: declared from :mod:`pcatmd_control.nodes.parameters` specs (descriptions with units,
ranges, read-only specimen); an override no declaration takes is refused at start with its name.
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, MutableMapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from pcatmd_control.config.specimen import (
    Specimen,
    default_config_path,
    read_parameter_file,
    specimen_from_parameters,
)
from pcatmd_control.errors import PcatmdError
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.parameters import ParameterError, ParamSpec
from pcatmd_control.nodes.parent_watch import watch_parent

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE

#: Relative names of the topic contract (docs/topics.md) that are not per floor.
EVENTS_TOPIC = "experiment/events"
RUN_METADATA_TOPIC = "experiment/run_metadata"

# --- QoS (docs/topics.md) -------------------------------------------------------------------------

#: History a loop publisher keeps (both clock modes): a recorder that falls behind for a moment
#: must not lose samples, and KEEP_LAST never blocks the writer.
PUBLISHER_DEPTH = 1000
#: What a loop subscription keeps in real time: only the newest samples, so a node that stalled
#: does not work through a backlog of stale ones.
REALTIME_DEPTH = 2


def data_qos(depth: int = PUBLISHER_DEPTH) -> QoSProfile:
    """Reliable, keep-last ``depth``, volatile (lock-step loop topics; every loop publisher)."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth)


#: Reliability a loop reader asks for (parameter ``sensor_qos``). ``auto`` starts reliable (lock-step
#: must be lossless; in real time a reliable reader is resent what a loaded machine's sockets drop:
#: on a busy machine best-effort readers drop samples the loop then misses, and the plant falls
#: back to the passive TMD) and turns best effort when a best-effort writer appears
#: (:class:`LoopReader`), so it matches every writer. ``reliable`` stays reliable (matches reliable
#: writers only, and says so);
#: ``best_effort`` matches best-effort writers -- an IMU driver on ``qos_profile_sensor_data`` --
#: and reliable ones from the start. ``best_available`` is Jazzy's BEST_AVAILABLE: decided once,
#: when the reader is created, from the writers already on the graph (reliable if all of them are,
#: or if there are none yet).
SENSOR_QOS_CHOICES = ("auto", "reliable", "best_effort", "best_available")


def reader_reliability(clock: str, sensor_qos: str = "auto") -> ReliabilityPolicy:
    """The reliability a loop reader for ``clock`` and parameter ``sensor_qos`` is created with
    (``auto``: reliable, until a best-effort writer appears: :class:`LoopReader`)."""
    if sensor_qos == "auto":
        return ReliabilityPolicy.RELIABLE
    try:
        return {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT,
                "best_available": ReliabilityPolicy.BEST_AVAILABLE}[sensor_qos]
    except KeyError:
        raise PcatmdError(f"sensor_qos: expected one of {', '.join(SENSOR_QOS_CHOICES)}, "
                          f"got {sensor_qos!r}") from None


def loop_qos(clock: str, sensor_qos: str = "auto") -> QoSProfile:
    """A loop subscription's QoS: lock-step lossless (keep 1000), real time the newest 2; its
    reliability from :func:`reader_reliability` (``sensor_qos``)."""
    qos = data_qos(REALTIME_DEPTH if clock == "realtime" else PUBLISHER_DEPTH)
    qos.reliability = reader_reliability(clock, sensor_qos)
    return qos


#: History of a loop publisher in lock-step (messages): as deep as the recorder's reader
#: (bag_recorder_node.LOCKSTEP_DEPTH). In lock-step the plant paces itself on the controllers, not
#: on the recorder, at 2000-7000 steps/s; a recorder whose Fast DDS receive thread is not scheduled
#: for a moment (a loaded machine) has its UDP socket buffer (212992 B, net.core.rmem_default)
#: overflow and the kernel drops datagrams -- measured: 104586 drops at the recorder's sockets in
#: one composed el_centro run -- and a reliable writer can resend only what its history still
#: holds: with 1000 (0.15-0.5 s of a lock-step run) a bag lacked 1200 of 10744 samples. A volatile
#: reliable writer removes a sample once every reader acknowledged it, so the history (memory)
#: follows the backlog only; KEEP_LAST never blocks the writer.
LOCKSTEP_PUBLISHER_DEPTH = 100_000


def writer_qos(clock: str) -> QoSProfile:
    """A loop publisher's QoS: reliable keep-last :data:`LOCKSTEP_PUBLISHER_DEPTH` in lock-step
    (a slow recorder is resent all it missed), :data:`PUBLISHER_DEPTH` in real time (200 Hz: 5 s
    of samples; a stale sample must not queue longer)."""
    return data_qos(PUBLISHER_DEPTH if clock == "realtime" else LOCKSTEP_PUBLISHER_DEPTH)


#: Liveliness lease (s) of the loop's command writers (the controller's ``atmd/force_command``,
#: the predictor's ``atmd/velocity_reference``), which the plant requests on its command input.
#: The writers offer MANUAL_BY_TOPIC: every command asserts it, and so does a steady timer of the
#: node (:meth:`PcatmdNode.create_command_publisher`, every quarter lease) -- so it holds while
#: the node's executor runs, even with no input to answer (its filter stalled), and through a
#: 333 ms send or a GC pause; it is lost about this long after a node stopped running: killed,
#: crashed, stopped as a whole (SIGSTOP) or taken out of its executor (the composed kill). In
#: lock-step that is what tells a dead controller (passive TMD at once) from a late one (waited
#: for: docs/lifecycle.md "Lock-step and the wall clock").
COMMAND_LIVELINESS_S = 1.0


def with_liveliness(qos: QoSProfile, lease_s: float = COMMAND_LIVELINESS_S,
                    kind: LivelinessPolicy = LivelinessPolicy.AUTOMATIC) -> QoSProfile:
    """``qos`` with liveliness ``kind`` of lease ``lease_s`` (s); ``lease_s <= 0``: as it is.

    A reader asks for AUTOMATIC (the weakest kind: any writer offering a lease <= its own
    matches); a writer offering a lease matches every reader that asks for none (the recorder,
    ``ros2 topic echo``)."""
    if lease_s > 0:
        qos.liveliness = kind
        qos.liveliness_lease_duration = Duration(seconds=lease_s)
    return qos


def command_qos(clock: str = "lockstep") -> QoSProfile:
    """A command writer's QoS: :func:`writer_qos` of ``clock`` offering MANUAL_BY_TOPIC liveliness
    of :data:`COMMAND_LIVELINESS_S` (asserted by :meth:`PcatmdNode.create_command_publisher`)."""
    return with_liveliness(writer_qos(clock), kind=LivelinessPolicy.MANUAL_BY_TOPIC)


#: The gains a phase controller runs (pcatmd_msgs_json ``applied_gains``), relative name.
APPLIED_GAINS_TOPIC = "atmd/applied_gains"
#: ... one message per gain set that took effect, kept for late joiners (transient-local, the last
#: 100 sets): a recorder started after the controller still gets what ran from the first sample.
APPLIED_GAINS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                               depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: experiment/events: reliable, a few deep, volatile (a late joiner does not see old events).
EVENTS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50)
#: experiment/run_metadata: one message per run, kept for late joiners (a recorder started after
#: the plant still gets it).
METADATA_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)

# --- stamps ------------------------------------------------------------------------------------------


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def sample_ns(k: int, dt: float) -> int:
    """Stamp of sample k (ns): ``k·Δt`` rounded once, so every node computes the same integer."""
    return round(k * dt * 1e9)


#: After the plant announces the end of a run, a node with ``exit_on_run_end`` stays this long
#: (s) before it exits (messages on other topics may still be in flight).
RUN_END_GRACE_S = 0.5
#: A node that ends by itself (the plant at the record's end, ``exit_on_run_end``) then stays at
#: most this long (s) more, until every reader has acknowledged what it published: its writer's
#: history is what a slow reader (a recorder on a loaded machine) is resent from, and it goes with
#: the process. A reader that never answers (a SIGKILLed one, until its lease ends) costs this.
ACK_WAIT_S = 10.0


#: ``PCATMD_STARTUP_TRACE=1``: every node process writes its start-up milestones to stderr (its
#: log), for ``python -m pcatmd_sim.bench.restart``. Off: no cost at all.
STARTUP_TRACE = os.environ.get("PCATMD_STARTUP_TRACE") == "1"


def startup_trace(what: str, wall: float | None = None) -> None:
    """One start-up milestone, ``startup-trace <what> wall=<s>`` on stderr (if tracing); ``wall``
    defaults to now (``time.time()``)."""
    if STARTUP_TRACE:
        print(f"startup-trace {what} wall={time.time() if wall is None else wall:.6f}", file=sys.stderr,
              flush=True)


class PcatmdNode(Node):
    """Base of the pcatmd nodes: declared parameters, health on /diagnostics, liveness, run end.

    Subclasses list their parameters in ``PARAMS``; every node also declares ``executor`` and the
    specimen tree. ``GAINS_RETUNABLE`` makes ``gains.*`` settable while running (controller).
    """

    PARAMS: tuple[ParamSpec, ...] = ()
    GAINS_RETUNABLE = False

    def __init__(self, name: str, **kwargs: Any) -> None:
        kwargs.pop("automatically_declare_parameters_from_overrides", None)
        super().__init__(name, **kwargs)
        self.finished = False  # set by a node that ends by itself (the plant at the record's end)
        self.exit_code = 0
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        # rclpy keeps the --params-file / -p / parameter_overrides values here until a declaration
        # takes them; with no automatic declaration, whatever is left over is unknown.
        overrides = {n: p.value for n, p in self._parameter_overrides.items()}
        try:
            prm.declare(self, (prm.EXECUTOR, *self.PARAMS), overrides)
            specimen = prm.specimen_specs(self._specimen_values(overrides), self.GAINS_RETUNABLE)
            prm.declare(self, specimen, overrides)
        except ParameterError:
            raise
        except Exception as err:  # an rclpy refusal we did not foresee: still one line
            raise ParameterError(f"{self.get_name()}: {err}") from None
        unknown = prm.unknown_overrides(self, overrides)
        if unknown:
            raise ParameterError(prm.unknown_message(self.get_fully_qualified_name(), unknown,
                                                   self._parameters))
        if (self.has_parameter("clock") and self.p("clock") == "realtime"
                and self.get_parameter("use_sim_time").value):
            raise ParameterError(f"{self.get_fully_qualified_name()}: use_sim_time: true is refused with "
                                 "clock:=realtime (the real-time loop stamps with the wall clock; sim time "
                                 "comes only from a lock-step plant's /clock): drop use_sim_time or run "
                                 "clock:=lockstep")
        self.add_pre_set_parameters_callback(self._integers_as_doubles)
        self.health: dict[str, Any] = {}
        self.level = OK
        self.message = "ok"
        #: Named conditions beside the node's own state (:meth:`set_condition`): key -> (level, text).
        self.conditions: dict[str, tuple[int, str]] = {}
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_last_wall = -math.inf
        self._diag_last_level: int | None = None
        self._diag_tokens = float(DIAGNOSTICS_BURST)
        self._diag_refilled = time.monotonic()
        self._input_window = [0, 0]  # [used, dropped] inputs since the last beat's check
        self._min_readers = int(self.p("min_subscribers")) if self.has_parameter("min_subscribers") else 0
        self._readers_ready = self._min_readers <= 0
        self._run_end_at: float | None = None
        self._clock_source: PcatmdNode | None = None
        self._last_input: float | None = None
        self._inputs_stale = False
        self._input_names = ""
        self.create_steady_timer(DIAGNOSTICS_MIN_PERIOD_S, self._diagnostics_tick)

    if STARTUP_TRACE:
        def create_subscription(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                                qos_profile: Any, **kwargs: Any) -> Any:
            """With the start-up trace: also note the first match and the first message."""
            from rclpy.event_handler import SubscriptionEventCallbacks

            first = [True]

            def traced(msg: Any) -> None:
                if first[0]:
                    first[0] = False
                    startup_trace(f"first message {topic}")
                callback(msg)

            kwargs.setdefault("event_callbacks", SubscriptionEventCallbacks(
                matched=lambda info: startup_trace(f"sub matched {topic} ({info.current_count})")))  # type: ignore[attr-defined]
            return super().create_subscription(msg_type, topic, traced, qos_profile, **kwargs)

        def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, **kwargs: Any) -> Any:
            """With the start-up trace: also note each match of the publisher."""
            from rclpy.event_handler import PublisherEventCallbacks

            kwargs.setdefault("event_callbacks", PublisherEventCallbacks(
                matched=lambda info: startup_trace(f"pub matched {topic} ({info.current_count})")))  # type: ignore[attr-defined]
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)

    # --- parameters -----------------------------------------------------------------------
    def _integers_as_doubles(self, params: list[Any]) -> list[Any]:
        """``ros2 param set NODE gains.Ga 400`` sends an INTEGER: for a parameter declared double
        it is taken as the double 400.0 (as ``-p gains.Ga:=400`` is at start), not refused."""
        from rclpy.parameter import Parameter

        out = []
        for param in params:
            if (param.type_ == Parameter.Type.INTEGER and self.has_parameter(param.name)
                    and self.get_parameter(param.name).type_ == Parameter.Type.DOUBLE):
                param = Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
            out.append(param)
        return out

    def p(self, name: str) -> Any:
        """A declared parameter's value (arrays as lists)."""
        return prm.value_of(self, name)

    @staticmethod
    def _specimen_values(overrides: dict[str, Any]) -> dict[str, Any]:
        """The specimen tree to declare: the overrides' if they give one, else the repo's config
        (a node started without a params file runs on the paper's specimen, never half of one)."""
        given = {n: v for n, v in overrides.items() if n.startswith("specimen.")}
        if given and all(g in overrides for g in prm.GAINS):
            defaults: dict[str, Any] = {}  # the launcher's case: no need to read the repo's file
        else:
            defaults = read_parameter_file(default_config_path())
        values = given or {n: v for n, v in defaults.items() if n.startswith("specimen.")}
        own = PcatmdNode._own_atmd_gains(overrides)
        for g in prm.GAINS:
            values[g] = overrides[g] if g in overrides else own.get(g, defaults.get(g, 0.0))
        # The list form's per-ATMD gains (gains.<name>.Ga / .ga) are declared as they are given.
        values.update({n: v for n, v in overrides.items() if n.startswith("gains.") and n not in prm.GAINS})
        return values

    @staticmethod
    def _own_atmd_gains(overrides: dict[str, Any]) -> dict[str, Any]:
        """With the list form, the ``gains.<name>.Ga`` / ``.ga`` the config (or ``pcatmd design``'s
        gains.yaml) gives for the ATMD this node serves (``atmd``, or the only one), as
        ``gains.Ga`` / ``gains.ga``: the pair its controller runs unless ``gains.Ga`` / ``gains.ga``
        are given themselves. Without this a hand-started controller of a tall building ran the
        paper specimen's gains (Ga 420.7 N·s/m from config/paper_specimen.yaml) without a word."""
        name = str(overrides.get("atmd") or "")
        names = overrides.get("specimen.atmds.names")
        if not name and isinstance(names, list | tuple) and len(names) == 1:
            name = str(names[0])
        if not name:
            return {}
        return {g: overrides[f"gains.{name}.{g.split('.', 1)[1]}"] for g in prm.GAINS
                if f"gains.{name}.{g.split('.', 1)[1]}" in overrides}

    @staticmethod
    def gains_origin(overrides: dict[str, Any]) -> str:
        """Where the ``gains.Ga`` / ``gains.ga`` a node declared came from (for its start-up log):
        given, the config's per-ATMD block, or '' when either is the repo's paper-specimen default."""
        own = PcatmdNode._own_atmd_gains(overrides)
        block = f"the config's gains.{overrides.get('atmd') or 'its ATMD'} block"
        where = {g: "given" if g in overrides else block if g in own else "" for g in prm.GAINS}
        if not all(where.values()):
            return ""
        if len(set(where.values())) == 1:
            return f"{where['gains.Ga']} (gains.Ga, gains.ga)" if where["gains.Ga"] == "given" else block
        return "; ".join(f"{g} {w}" for g, w in where.items())

    def flat_parameters(self, prefixes: Iterable[str] = ("specimen.", "gains.")) -> dict[str, Any]:
        pre = tuple(prefixes)
        return {n: self.p(n) for n in self._parameters if n.startswith(pre)}

    def specimen(self, overrides: dict[str, Any] | None = None) -> Specimen:
        """The specimen of the parameters. With the list form (``specimen.atmds``, several
        ATMDs) it is the one-ATMD view of the ATMD named by the ``atmd`` parameter
        (:meth:`Specimen.atmd_view`): a node set serves one ATMD and knows only it."""
        flat = self.flat_parameters()
        flat.update(overrides or {})
        from pcatmd_control.config.specimen import is_list_form

        if not is_list_form(flat):
            return specimen_from_parameters(flat)
        ms = self.every_atmd_specimen(flat)
        name = str(self.p("atmd")) if self.has_parameter("atmd") else ""
        if not name:
            if ms.n_atmds != 1:
                raise PcatmdError(f"atmd: the config lists {ms.n_atmds} ATMDs ({', '.join(ms.names)}): "
                                  "give the one this node serves (-p atmd:=<name>)")
            name = ms.names[0]
        return ms.atmd_view(name)

    def every_atmd_specimen(self, flat: dict[str, Any] | None = None) -> Any:
        """Every ATMD of the parameters as a :class:`~pcatmd_control.config.specimen.Specimen`
        (the one-ATMD form as one ATMD named ``floor<j>``)."""
        from pcatmd_control.config.specimen import is_list_form, specimen_from_parameters

        flat = dict(self.flat_parameters() if flat is None else flat)
        if not is_list_form(flat):
            return specimen_from_parameters(flat)
        # gains.Ga / gains.ga are this node's run parameters (the one pair it runs), not the
        # list form's per-ATMD gains.
        return specimen_from_parameters({k: v for k, v in flat.items() if k not in prm.GAINS})

    def atmd_topic(self, key: str, floor: int) -> str:
        """This node's relative name of its ATMD's topic ``key``
        (:func:`pcatmd_control.graph.topic_names.atmd_topic`): with a config that lists its ATMDs the
        node set runs in the ATMD's own namespace, and the names are those inside it."""
        from pcatmd_control.config.specimen import is_list_form
        from pcatmd_control.graph.topic_names import atmd_topic

        return atmd_topic(key, floor, own_namespace=is_list_form(self.flat_parameters()))

    # --- timers, readers ------------------------------------------------------------------
    def create_steady_timer(self, period_s: float, callback: Callable[[], None]) -> Any:
        """A timer on the steady clock: it ticks whether or not sim time moves."""
        return self.create_timer(period_s, callback, clock=self.steady)

    def create_command_publisher(self, msg_type: Any, topic: str, clock: str) -> Any:
        """A loop command writer (:func:`command_qos` of ``clock``: lock-step keeps what a slow
        recorder may still need) whose liveliness a steady timer asserts every quarter of
        :data:`COMMAND_LIVELINESS_S`: alive while this node runs, answering or not; lost about a
        lease after it stopped (the plant's lock-step watch)."""
        pub = self.create_publisher(msg_type, topic, command_qos(clock))
        self.create_steady_timer(COMMAND_LIVELINESS_S / 4.0, pub.assert_liveliness)
        return pub

    def readers_ready(self, pub: Any) -> bool:
        """Whether ``pub`` is matched with at least ``min_subscribers`` readers (0 = don't wait).

        Seeing a reader on the graph is not the same as this publisher being matched with it.
        A relay node that holds back its first answer until its own readers (the recorder among
        them) are matched makes the lock-step handshake -- the plant re-sends sample 0 until the
        loop answers -- wait for them, so no reader misses the start of a run. Latched once true.
        """
        if not self._readers_ready:
            if pub.get_subscription_count() >= self._min_readers:
                self._readers_ready = True
            else:
                self.health["waiting_for_readers"] = self.health.get("waiting_for_readers", 0) + 1
        return self._readers_ready

    def reader_qos(self) -> QoSProfile:
        """A loop reader's QoS for this node's ``clock`` and ``sensor_qos`` (:func:`loop_qos`)."""
        clock = str(self.p("clock")) if self.has_parameter("clock") else "lockstep"
        return loop_qos(clock, self.sensor_qos())

    def sensor_qos(self) -> str:
        """Parameter ``sensor_qos`` (``auto`` when the node has none)."""
        return str(self.p("sensor_qos")) if self.has_parameter("sensor_qos") else "auto"

    def create_loop_subscription(self, msg_type: Any, topic: str, callback: Callable[[bytes], None],
                                 qos: QoSProfile | None = None,
                                 on_incompatible: Callable[[Any], None] | None = None) -> LoopReader:
        """A loop reader (raw CDR bytes to ``callback``) with ``qos`` (default :meth:`reader_qos`).

        With ``sensor_qos:=auto`` it starts reliable (lossless for pcatmd's own reliable writers)
        and turns best effort the first time a best-effort writer (an IMU driver on
        ``qos_profile_sensor_data``, ``ros2 topic pub --qos-profile sensor_data``) is on its topic:
        a best-effort reader matches best-effort and reliable writers alike, so from then on every
        writer is matched; one log line says so. Any other writer it cannot match is one warning
        line (``incompatible_writers`` on /diagnostics), once per topic, or goes to
        ``on_incompatible`` (the plant's command readers)."""
        return LoopReader(self, msg_type, topic, callback, qos if qos is not None else self.reader_qos(),
                          self.sensor_qos() == "auto", on_incompatible)

    def late_tolerance_ns(self, dt: float) -> int:
        """Parameter ``late_tolerance_s`` in ns; 0 (or no such parameter) = one sample time ``dt`` (s)."""
        tol = float(self.p("late_tolerance_s")) if self.has_parameter("late_tolerance_s") else 0.0
        return round((tol if tol > 0 else dt) * 1e9)

    def time_jumped_back(self, ns: int, last_ns: int) -> None:
        """An input stamped ``ns`` (ns) came after ``last_ns`` (ns): count it, log it, WARN (the
        node resets its own state); the WARN clears after :data:`TIME_JUMP_WARN_S` without one."""
        self.health["time_jumps_back"] = self.health.get("time_jumps_back", 0) + 1
        self.health["last_time_jump_back_s"] = round((last_ns - ns) * 1e-9, 6)
        self._last_jump = time.monotonic()
        self.get_logger().warning(
            f"input stamps jumped back {(last_ns - ns) * 1e-9:.3f} s (from {last_ns * 1e-9:.3f} s to "
            f"{ns * 1e-9:.3f} s): state reset, the sample taken as new")
        self.set_condition("time_jump", WARN, "input stamps jumped back in time: state reset")
        if not getattr(self, "_jump_timer", None):
            self._jump_timer = self.create_steady_timer(1.0, self._clear_time_jump)

    def _clear_time_jump(self) -> None:
        if time.monotonic() - self._last_jump >= TIME_JUMP_WARN_S:
            self.clear_condition("time_jump")

    # --- liveness and the end of a run ------------------------------------------------------
    def watch_inputs(self, topics: Iterable[str], timeout_s: float) -> None:
        """Report STALE on /diagnostics when no input arrived for ``timeout_s`` (steady clock).

        The node calls :meth:`input_arrived` for every input message."""
        self._input_names = ", ".join(self.resolve_topic_name(t) for t in topics)
        self._stale_timeout = float(timeout_s)
        self.health.setdefault("stale_events", 0)
        self.message = f"waiting for the first sample on {self._input_names}"
        # Check at a fifth of the timeout: STALE is reported within 1.2 x timeout of the last input.
        self.create_steady_timer(max(0.01, self._stale_timeout / 5.0), self._check_inputs)

    def input_arrived(self) -> None:
        first = self._last_input is None
        self._last_input = time.monotonic()
        if self._inputs_stale or first:
            if self._inputs_stale:
                self.get_logger().info(f"input resumed on {self._input_names}")
            self._inputs_stale = False
            self.health.pop("silent_s", None)
            self.set_status(OK, "input resumed" if not first else "ok")

    def _check_inputs(self) -> None:
        if self._last_input is None:
            return
        silent = time.monotonic() - self._last_input
        if self._inputs_stale:
            # Keep the silence current for the beat (a new figure is no change of state).
            self.health["silent_s"] = round(silent, 3)
            return
        if silent > self._stale_timeout:
            self._inputs_stale = True
            self.health["stale_events"] += 1
            self.health["silent_s"] = round(silent, 3)
            self.get_logger().warning(f"stale input: nothing on {self._input_names} for {silent:.2f} s")
            self.set_status(STALE, f"stale input: nothing on {self._input_names}")

    def unacknowledged_topics(self) -> list[str]:
        """Topics of this node's publishers whose samples some matched reliable reader has not
        acknowledged yet (``/diagnostics``, a status beat, aside). Non-blocking."""
        from rclpy.duration import Duration

        now = Duration(seconds=0)
        return [pub.topic_name for pub in self.publishers
                if pub.topic_name != "/diagnostics" and not pub.wait_for_all_acked(now)]

    @property
    def inputs_stale(self) -> bool:
        return self._inputs_stale

    def exit_on_run_end(self, grace_s: float = RUN_END_GRACE_S) -> None:
        """With parameter ``exit_on_run_end``: finish ``grace_s`` after the plant announces the end of
        a run (``run_finished`` / ``run_aborted`` on experiment/events)."""
        if not self.p("exit_on_run_end"):
            return
        self._run_end_grace = grace_s
        self.create_subscription(String, EVENTS_TOPIC, self._on_event, EVENTS_QOS)
        self.create_steady_timer(0.05, self._check_run_end)

    def _on_event(self, msg: String) -> None:
        if run_end_event(msg.data) and self._run_end_at is None:
            self._run_end_at = time.monotonic() + self._run_end_grace
            self.get_logger().info("the plant announced the end of the run: exiting (exit_on_run_end)")

    def _check_run_end(self) -> None:
        if self._run_end_at is not None and time.monotonic() >= self._run_end_at:
            self.finished = True

    # --- health ---------------------------------------------------------------------------
    # What /diagnostics says: one status per node, its level the highest of the node's own state
    # (set_status) and its named conditions (set_condition), its message that level's text, the
    # figures in values[] (self.health). A change of level goes out at once (a burst allowance
    # bounds a flapping one), anything else with the 1 Hz beat.

    def set_status(self, level: Any, message: str) -> None:
        """The node's own state: ``level`` (OK/WARN/ERROR/STALE) and a text without figures (those
        belong in ``self.health``, published as values[])."""
        self.level, self.message = level, message
        self.publish_diagnostics()

    def set_condition(self, key: str, level: Any, message: str = "") -> None:
        """A named condition beside the node's own state (``stroke_limit``, ``interlock``, ...):
        ``level`` with its ``message``; OK clears it. The highest level of all is published."""
        if _level_of(level) == 0:
            self.clear_condition(key)
            return
        self.conditions[key] = (_level_of(level), message or key)
        self.publish_diagnostics()

    def clear_condition(self, key: str) -> None:
        """Drop the condition ``key`` (no-op if it is not set)."""
        if self.conditions.pop(key, None) is not None:
            self.publish_diagnostics()

    def status_level(self) -> tuple[int, str]:
        """(level, message) to publish: the highest level wins; on a tie the node's own state."""
        level, message = _level_of(self.level), self.message
        for lv, text in self.conditions.values():
            if lv > level:
                level, message = lv, text
        return level, message

    def count_input(self, used: bool) -> None:
        """Count one input message as used or dropped (stale, out of order, rejected): a node that
        drops most of what it receives says so (WARN, ERROR when it used none) at the next beat."""
        self._input_window[0 if used else 1] += 1

    def _check_input_use(self) -> None:
        used, dropped = self._input_window
        self._input_window = [0, 0]
        if used + dropped >= INPUT_JUDGED_MIN and dropped >= used:
            self.health["dropped_input_share"] = round(dropped / (used + dropped), 3)
            level = ERROR if used == 0 else WARN
            self.set_condition("input_dropped", level, "dropping most of its input (see the *_dropped "
                                                      "values)" if used else "dropping all of its input")
        else:  # most input used, or too little to judge (no input at all: STALE says it)
            self.health.pop("dropped_input_share", None)
            self.clear_condition("input_dropped")

    def publish_diagnostics(self, force: bool = False) -> None:
        """Publish the status at once if its level changed (or ``force``), while the burst allowance
        lasts (:data:`DIAGNOSTICS_BURST` messages, one more every :data:`DIAGNOSTICS_REFILL_S`):
        a level that flaps every sample is then carried by the beat instead of flooding the topic.
        Same level: nothing now, the beat carries the new text and values."""
        level, _ = self.status_level()
        if not force and level == self._diag_last_level:
            return
        now = time.monotonic()
        self._diag_tokens = min(DIAGNOSTICS_BURST,
                                self._diag_tokens + (now - self._diag_refilled) / DIAGNOSTICS_REFILL_S)
        self._diag_refilled = now
        if self._diag_tokens >= 1.0:
            self._diag_tokens -= 1.0
            self._send_diagnostics()
        # else: the next beat (at most DIAGNOSTICS_BEAT_S on) carries the new level

    def _diagnostics_tick(self) -> None:
        now = time.monotonic()
        if now - self._diag_last_wall >= DIAGNOSTICS_BEAT_S - 1e-3:
            self._check_input_use()
            self._send_diagnostics()

    def _send_diagnostics(self) -> None:
        level, message = self.status_level()
        st = DiagnosticStatus()
        st.level = bytes([level])
        st.name = f"pcatmd: {self.get_fully_qualified_name()}"
        st.hardware_id = "pcatmd"
        st.message = message
        values = dict(self.health)
        for key, (lv, text) in self.conditions.items():
            values[f"condition.{key}"] = f"{_LEVEL_NAMES.get(lv, lv)}: {text}"
        st.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.diagnostics_stamp()
        arr.status = [st]
        self._diag_pub.publish(arr)
        self._diag_last_wall = time.monotonic()
        self._diag_last_level = level

    def diagnostics_stamp(self) -> Time:
        """The node clock: sim time with use_sim_time, else the system clock (or, composed, the
        clock of the node given to :meth:`share_clock_of`)."""
        if self._clock_source is not None:
            return self._clock_source.diagnostics_stamp()
        return self.get_clock().now().to_msg()

    def share_clock_of(self, source: PcatmdNode) -> None:
        """Take time from ``source`` in this process instead of from /clock over DDS.

        For nodes composed with the plant in one process (lock-step): the plant *is* the sim
        clock, and a /clock subscription per node would cost a Python callback per node and step
        for nothing. The node's ``use_sim_time`` stays what it was; only the transport changes.
        """
        self._clock_source = source if source is not self else None
        # rclpy's TimeSource holds the /clock subscription (private attribute, stable since Dashing).
        ts = getattr(self, "_time_source", None)
        if ts is not None:
            ts.detach_node()


class LoopReader:
    """A loop subscription (raw CDR bytes) that follows the writers' reliability (``sensor_qos``).

    ``auto``: reliable while every writer on the topic is reliable -- lock-step must be lossless
    and a reliable reader gets resent what a loaded machine's sockets drop -- and best effort from
    the first best-effort writer on: the reliable reader's incompatible-QoS event (RELIABILITY)
    makes it create a best-effort reader with the same callback and history, then destroy the
    reliable one. A best-effort reader matches reliable writers too, so every writer is matched
    from then on; a sample that reaches both readers in the swap is a repeat, which every node
    answers from its cache. The swap is one-way (a best-effort writer may come back) and one log
    line. Jazzy's BEST_AVAILABLE cannot do this: rmw_fastrtps decides it once, when the reader is
    created, from the writers already discovered.
    """

    def __init__(self, node: PcatmdNode, msg_type: Any, topic: str, callback: Callable[[bytes], None],
                 qos: QoSProfile, auto: bool,
                 on_incompatible: Callable[[Any], None] | None = None) -> None:
        self.node, self.msg_type, self.topic, self.callback = node, msg_type, topic, callback
        self.qos = qos
        self.follows_writers = auto and qos.reliability == ReliabilityPolicy.RELIABLE
        self.on_incompatible = on_incompatible
        self._warned = False
        self._swap_timer: Any = None
        self.sub = self._create(qos)

    @property
    def reliability(self) -> ReliabilityPolicy:
        """The reliability the reader asks for now."""
        return self.qos.reliability

    def get_publisher_count(self) -> int:
        """Writers matched with the reader now."""
        return self.sub.get_publisher_count()

    def _create(self, qos: QoSProfile) -> Any:
        from rclpy.event_handler import SubscriptionEventCallbacks

        return self.node.create_subscription(
            self.msg_type, self.topic, self.callback, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible))

    def _on_incompatible(self, info: Any) -> None:
        kind = info.last_policy_kind.name
        if self.follows_writers and kind.endswith("RELIABILITY"):
            # Swap outside the event's own callback (it belongs to the reader being destroyed).
            if self._swap_timer is None:
                self._swap_timer = self.node.create_steady_timer(0.001, self._to_best_effort)
            return
        if self.on_incompatible is not None:
            self.on_incompatible(info)
            return
        health = self.node.health
        health["incompatible_writers"] = health.get("incompatible_writers", 0) + 1
        if self._warned:
            return
        self._warned = True
        hint = (": a best-effort writer (qos_profile_sensor_data) needs -p sensor_qos:=auto or best_effort"
                if kind.endswith("RELIABILITY") else "")
        self.node.get_logger().warning(f"a publisher on {self.node.resolve_topic_name(self.topic)} is not "
                                       f"matched: incompatible QoS ({kind}){hint}")

    def _to_best_effort(self) -> None:
        if self._swap_timer is not None:
            self._swap_timer.cancel()
            self.node.destroy_timer(self._swap_timer)
        if not self.follows_writers:
            return
        self.follows_writers = False
        qos = QoSProfile(depth=self.qos.depth, history=self.qos.history, durability=self.qos.durability,
                         reliability=ReliabilityPolicy.BEST_EFFORT, liveliness=self.qos.liveliness,
                         liveliness_lease_duration=self.qos.liveliness_lease_duration)
        old, self.sub, self.qos = self.sub, self._create(qos), qos
        self.node.destroy_subscription(old)
        self.node.health["best_effort_readers"] = self.node.health.get("best_effort_readers", 0) + 1
        self.node.get_logger().info(
            f"{self.node.resolve_topic_name(self.topic)}: a best-effort writer is on the topic: its reader "
            "is best effort from now on and matches every writer (sensor_qos:=reliable keeps it reliable)")


class RejectCounter:
    """Counts inputs a node does not apply, per reason; once a reason passes
    :attr:`LOG_COUNT` rejections within :attr:`WINDOW_S`, one warning line says why (once per
    reason: a writer that keeps sending the wrong thing is named, the log is not flooded)."""

    LOG_COUNT = 5
    WINDOW_S = 1.0

    def __init__(self, logger: Any, what: str = "input") -> None:
        self.logger = logger
        self.what = what
        self.counts: dict[str, int] = {}
        self.total = 0
        self._window: dict[str, tuple[float, int]] = {}
        self.logged: set[str] = set()

    def reject(self, reason: str, why: str) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self.total += 1
        if reason in self.logged:
            return
        now = time.monotonic()
        start, n = self._window.get(reason, (now, 0))
        if now - start > self.WINDOW_S:
            start, n = now, 0
        n += 1
        self._window[reason] = (start, n)
        if n >= self.LOG_COUNT:
            self.logged.add(reason)
            self.logger.warning(f"{self.what}s rejected ({reason}, {self.counts[reason]} so far): {why}")


def run_end_event(text: str) -> bool:
    """Whether an experiment/events payload announces the end of a run."""
    if "run_finished" not in text and "run_aborted" not in text:
        return False
    try:
        return json.loads(text).get("event") in ("run_finished", "run_aborted")
    except (ValueError, AttributeError):
        return False


#: Inputs a beat must have seen before a node judges that it drops most of them.
INPUT_JUDGED_MIN = 10
#: A time jump back keeps the node's status at WARN this long (s) after the last one.
TIME_JUMP_WARN_S = 5.0
#: /diagnostics of a node: a beat at most this long (s) after its last message ...
DIAGNOSTICS_BEAT_S = 1.0
#: ... checked this often (s) ...
DIAGNOSTICS_MIN_PERIOD_S = 0.5
#: ... and a change of level at once, up to this many in a burst, one more allowed every
#: DIAGNOSTICS_REFILL_S (s): at most 60 beats + 30 changes + the burst (96) a minute.
DIAGNOSTICS_BURST = 6
DIAGNOSTICS_REFILL_S = 2.0
_LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def _level_of(level: Any) -> int:
    """A DiagnosticStatus level as an int (rclpy gives the byte field as ``bytes``)."""
    return level[0] if isinstance(level, bytes | bytearray) else int(level)


def _text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    if isinstance(v, dict | list):
        return json.dumps(v)
    return str(v)


#: Executors a node process can spin on (parameter ``executor``). ``events`` is rclpy's C++
#: EventsExecutor: per message it skips the wait-set rebuild the Python SingleThreadedExecutor
#: does, which is most of a hop's cost in a lock-step chain (docs/nodes.md has the figures).
EXECUTORS = prm.EXECUTORS
DEFAULT_EXECUTOR = "events"


def make_executor(kind: str, context: Any = None) -> Any:
    """An executor of ``kind`` (``events`` | ``single``) on ``context`` (None = the default)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise PcatmdError(f"executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")


class StopOnSignal:
    """SIGINT/SIGTERM handlers that only set a flag, installed instead of rclpy's own.

    rclpy's handler shuts the context down from inside the signal; the EventsExecutor does not
    watch for that, and REFERENCE §5 saw relay processes on it ignore SIGTERM. Here the handler
    just records the signal; the spin loop checks the flag between ``spin_once`` calls, whose
    timeout bounds the reaction time. The previous handlers are restored by :meth:`restore`.
    The handlers are installed even where the signal was ignored: a node started in the background
    of a non-interactive shell inherits SIGINT ignored, and a Ctrl-C to its process group must
    still close it (and its bag).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        self.signum = signum

    @property
    def stopped(self) -> bool:
        return self.signum is not None

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()


def spin_node(factory: Callable[[], PcatmdNode], args: list[str] | None = None) -> int:
    """Jazzy-safe main of one node: :func:`spin_nodes` with one factory."""
    return spin_nodes([factory], args)


def spin_nodes(factories: Sequence[Callable[[], PcatmdNode]], args: list[str] | None = None) -> int:
    """Jazzy-safe main: ``rclpy.init`` returns None (no context manager); build every node of
    ``factories`` (in order) and spin them on one executor (the first node's parameter
    ``executor``: ``events`` | ``single``) until SIGINT/SIGTERM or every node says it is finished;
    always destroy the nodes and ``try_shutdown``. A signal ends the loop within
    ``SPIN_TIMEOUT_S``. Bad input (a params file rcl cannot parse, an unknown or out-of-range
    parameter) is one line on stderr and exit code 2. The exit code is the largest of the nodes'."""
    age0 = process_age_s()
    if age0 is not None:
        startup_trace("process start", time.time() - age0)
    startup_trace("imports done")
    stop = StopOnSignal()
    watch_parent()  # a node goes with its parent (launcher or `ros2 run`): SIGTERM, caught above
    nodes: list[PcatmdNode] = []
    executor = None
    try:
        use_fast_discovery()
        try:
            rclpy.init(args=args if args is not None else sys.argv,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as err:  # rcl's own argument / params-file errors (RCLError)
            print(f"error: --ros-args: {str(err).splitlines()[0]}", file=sys.stderr)
            return 2
        startup_trace("rclpy.init done")
        if stop.stopped:
            return 0
        for factory in factories:
            nodes.append(factory())
        startup_trace("node built")
        kind = str(nodes[0].p("executor"))
        executor = make_executor(kind)
        for node in nodes:
            node.health.setdefault("executor", kind)
            executor.add_node(node)
        age = process_age_s()
        for node in nodes:
            node.get_logger().info(f"ready {age:.2f} s after the process started" if age is not None
                                   else "ready")
        # Everything built so far (rclpy, numpy, the nodes) lives for the whole run: moving it out
        # of the collector's generations keeps a full collection from pausing the loop for ms.
        gc.collect()
        gc.freeze()
        while not stop.stopped and rclpy.ok() and not all(node.finished for node in nodes):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        # Ended by itself: keep the writers (and their histories) until every reader has what was
        # published -- a recorder stalled past the run's end is resent the end of the run from
        # here (docs/lifecycle.md); a signal still ends this at once.
        end = time.monotonic() + ACK_WAIT_S
        while (all(node.finished for node in nodes) and not stop.stopped and rclpy.ok()
               and time.monotonic() < end and any(node.unacknowledged_topics() for node in nodes)):
            executor.spin_once(timeout_sec=0.02)
        return max(int(node.exit_code) for node in nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except PcatmdError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


#: Fast DDS profile of every node process (announcement period 0.25 s instead of 3 s).
FAST_DISCOVERY_PROFILE = Path(__file__).with_name("fastdds_discovery.xml")


def use_fast_discovery(env: MutableMapping[str, str] | None = None) -> None:
    """Point Fast DDS at :data:`FAST_DISCOVERY_PROFILE` unless a profile file is already set.

    Why: with discovery on loopback (unicast), a node that joins a running graph -- a restarted
    controller -- is matched only after the running nodes' next participant announcement, every
    3 s by default; and its samples, sent over shared memory, did not reach it for 1-3 s when it
    took the place of one killed a moment before (the profile's comment has the details). Must
    run before the process's first participant is created (``rclpy.init``/first node).

    With ``PCATMD_NETWORK`` set (``subnet``: an ATMD's node set on another computer), the
    discovery range and profile of that network instead (:func:`pcatmd_control.graph.network.apply_network`).
    """
    env = os.environ if env is None else env
    from pcatmd_control.graph.network import NETWORK_ENV, apply_network

    if env.get(NETWORK_ENV):
        apply_network(env)
    elif FAST_DISCOVERY_PROFILE.is_file():
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FAST_DISCOVERY_PROFILE))


def process_age_s() -> float | None:
    """Seconds since this process started (Linux /proc), or None where that is not available."""
    try:
        start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime_s = float(Path("/proc/uptime").read_text().split()[0])
        return uptime_s - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


#: Longest blocking wait of the spin loop (s): bounds how long a signal waits to be seen.
SPIN_TIMEOUT_S = 0.1
