"""The base of every pcatmd node (:class:`PcatmdNode`: parameters, names, time, liveness, run end)
and of the three relay nodes (:class:`RelayNode`: the relay rule's ROS side).

Nodes are thin: each wraps one pure object (IirFilter, PhaseControlLaw, VelocityPredictor,
ShakingTablePlant) and the modules of this package hold the ROS plumbing they have in common:
this one, :mod:`~pcatmd_control.nodes.qos` (the topic contract's QoS),
:mod:`~pcatmd_control.nodes.diagnostics` (health on /diagnostics),
:mod:`~pcatmd_control.nodes.relay` (the relay rule, pure) and :mod:`~pcatmd_control.nodes.spin`
(the Jazzy-safe main).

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

import json
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from pcatmd_control.config.specimen import (
    Specimen,
    default_config_path,
    read_parameter_file,
    specimen_from_parameters,
)
from pcatmd_control.errors import PcatmdError
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.diagnostics import OK, STALE, WARN, DiagnosticsNode
from pcatmd_control.nodes.imu_cdr import imu_sample
from pcatmd_control.nodes.joint_state_cdr import joint_state_sample
from pcatmd_control.nodes.parameters import ParameterError, ParamSpec
from pcatmd_control.nodes.qos import (
    COMMAND_LIVELINESS_S,
    EVENTS_QOS,
    EVENTS_TOPIC,
    METADATA_QOS,
    RUN_METADATA_TOPIC,
    LoopReader,
    command_qos,
    loop_qos,
)
from pcatmd_control.nodes.relay import (
    ANSWER_AGAIN,
    DROP_STALE,
    JUMP_BACK,
    REJECT_NON_FINITE,
    TAKE,
    Input,
    RelayRule,
    SampleInputs,
)
from pcatmd_control.nodes.spin import STARTUP_TRACE, startup_trace

#: A time jump back keeps the node's status at WARN this long (s) after the last one.
TIME_JUMP_WARN_S = 5.0
#: The value fields of a JointState, in message order.
JOINT_STATE_FIELDS = ("position", "velocity", "effort")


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


class PcatmdNode(DiagnosticsNode):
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
        self.start_diagnostics()
        self._run_end_at: float | None = None
        self._last_input: float | None = None
        self._inputs_stale = False
        self._input_names = ""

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

    def create_events_publisher(self, prefix: str = "") -> Any:
        """A writer of ``<prefix>experiment/events`` (pcatmd_msgs_json events, :data:`EVENTS_QOS`);
        ``prefix``: a relative namespace ending in ``/`` (an ATMD's own), '' for the node's."""
        return self.create_publisher(String, prefix + EVENTS_TOPIC, EVENTS_QOS)

    def create_run_metadata_publisher(self) -> Any:
        """The writer of ``experiment/run_metadata`` (one message a run, kept for late joiners)."""
        return self.create_publisher(String, RUN_METADATA_TOPIC, METADATA_QOS)

    def subscribe_run_metadata(self, callback: Callable[[String], None]) -> Any:
        """Read ``experiment/run_metadata`` (transient-local: a node started after the plant still
        gets the run's message) into ``callback``."""
        return self.create_subscription(String, RUN_METADATA_TOPIC, callback, METADATA_QOS)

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



def run_end_event(text: str) -> bool:
    """Whether an experiment/events payload announces the end of a run."""
    if "run_finished" not in text and "run_aborted" not in text:
        return False
    try:
        return json.loads(text).get("event") in ("run_finished", "run_aborted")
    except (ValueError, AttributeError):
        return False


class RelayNode(PcatmdNode):
    """Base of the three relay nodes (filter, phase controller, velocity predictor).

    Every input goes through the relay rule (:class:`~pcatmd_control.nodes.relay.RelayRule`:
    take / answer again / drop stale / reject non-finite / hold / jump back) and this class
    carries out its verdict: the cached answer published again, a jump back logged, said as WARN
    and the node's state reset (:meth:`reset_state`), stale and non-finite inputs counted as
    dropped for the share /diagnostics judges. The node says only what it computes: with one
    input it overrides :meth:`take` (each admitted input) and answers with :meth:`publish_answer`;
    with several (``inputs`` of :meth:`start_relay`) it implements :meth:`answer`, which gets
    each sample once all its inputs came (:class:`~pcatmd_control.nodes.relay.SampleInputs`). The
    counters are the rule's (:data:`~pcatmd_control.nodes.relay.COUNTERS`, in ``self.health``),
    the same names for the three.
    Subclasses declare ``min_subscribers``, ``clock`` and ``late_tolerance_s``.
    """

    #: The status text (WARN) after a rejected non-finite input.
    REJECTED_TEXT = "rejected non-finite input"
    #: Every this many answers a node whose own state is not OK (and whose input is not stale)
    #: says OK again: a WARN for a rejected or stale input outlives it by at most this many samples.
    OK_EVERY = 200

    def start_relay(self, dt: float, pub: Any, inputs: Sequence[str] = ()) -> None:
        """Start the rule for samples ``dt`` (s) apart, answering on ``pub``, a sample made of the
        ``inputs`` named (none: :meth:`take` is the node's); after ``self.health`` holds the
        node's own counters (the rule adds its own)."""
        self.pub = pub
        self.realtime = self.p("clock") == "realtime"
        self._readers_ready = int(self.p("min_subscribers")) <= 0
        self.rule: RelayRule[Any] = RelayRule(self.late_tolerance_ns(dt), self.health)
        self.inputs = SampleInputs(inputs)

    def relay_imu(self, raw: bytes, name: str, answers: bool = False) -> None:
        """An Imu (CDR bytes) as input ``name`` (its ``linear_acceleration.x``, m/s²) of the sample
        of its stamp; ``answers``: a repeat of it is answered from the cache."""
        self.input_arrived()
        sec, nsec, x, _ = imu_sample(raw)
        self.relay(Input(sec * 1_000_000_000 + nsec, (x,), name, answers))

    def relay(self, inp: Input[Any]) -> None:
        """Carry out the rule's verdict on ``inp``: admitted, it goes to :meth:`take`."""
        now = self.get_clock().now().nanoseconds if self.realtime else None
        verdict = self.rule.decide(inp, now)
        if verdict == TAKE:
            self.count_input(True)
            self.take(inp)
        elif verdict == ANSWER_AGAIN:
            self.pub.publish(self.rule.last_out)
        elif verdict == JUMP_BACK:
            series = self.rule.series
            self.time_jumped_back(series[0].ns, self.rule.jumped_from_ns)
            self.reset_state()
            for again in series:
                self.relay(again)
        elif verdict == DROP_STALE:
            self.count_input(False)  # answering it would miss its deadline anyway
        elif verdict == REJECT_NON_FINITE:
            self.count_input(False)
            self.set_status(WARN, self.REJECTED_TEXT)
        # IGNORE_REPEAT, HOLD: nothing to do (the next input tells a stray from a jump back)

    def joint_state_input(self, raw: bytes, *needed: str
                          ) -> tuple[int, tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None:
        """A JointState (CDR bytes) arrived: (stamp in ns, position, velocity, effort), or None when
        one of the ``needed`` fields (``position``, ``velocity``, ``effort``) is empty -- a message
        the node cannot use, counted in ``rejected_samples``."""
        self.input_arrived()
        sec, nsec, *fields = joint_state_sample(raw)
        pos, vel, eff = fields
        if any(not fields[JOINT_STATE_FIELDS.index(name)] for name in needed):
            self.health["rejected_samples"] += 1
            return None
        return sec * 1_000_000_000 + nsec, pos, vel, eff

    def take(self, inp: Input[Any]) -> None:
        """An admitted input (``item``: its name): kept by stamp; once every input of its sample
        came and the node's readers are matched, :meth:`answer` (else kept: the plant's re-send of
        the sample completes it again)."""
        if self.inputs.put(inp.item, inp.ns, inp.values) and self.readers_ready(self.pub):
            self.answer(inp.ns, self.inputs.take(inp.ns))

    def answer(self, ns: int, got: dict[str, tuple[float, ...]]) -> None:
        """Answer the sample stamped ``ns`` (ns) from its inputs' values by name (:meth:`take`)."""
        raise NotImplementedError

    def reset_state(self) -> None:
        """After a jump back: forget the node's state (the kept inputs; a node with more state
        extends this)."""
        self.inputs.clear()

    def publish_answer(self, ns: int, out: bytes, counter: str) -> int:
        """Publish ``out``, the answer to the sample stamped ``ns`` (ns): the rule answers a repeat
        of ``ns`` with it; counted in ``health[counter]``, whose new value is returned."""
        self.pub.publish(out)
        self.rule.answered(ns, out)
        self.health[counter] += 1
        return int(self.health[counter])

    def ok_again(self, answers: int, also: bool = True) -> None:
        """Every :data:`OK_EVERY` ``answers``: a node whose own state is not OK says OK, unless its
        input is stale or ``also`` is false (the node knows of another fault)."""
        if answers % self.OK_EVERY == 0 and self.level != OK and also and not self.inputs_stale:
            self.set_status(OK, "ok")

    def readers_ready(self, pub: Any) -> bool:
        """Whether ``pub`` is matched with at least ``min_subscribers`` readers (0 = don't wait).

        Seeing a reader on the graph is not the same as this publisher being matched with it.
        A relay node that holds back its first answer until its own readers (the recorder among
        them) are matched makes the lock-step handshake -- the plant re-sends sample 0 until the
        loop answers -- wait for them, so no reader misses the start of a run. Latched once true.
        """
        if not self._readers_ready:
            if pub.get_subscription_count() >= int(self.p("min_subscribers")):
                self._readers_ready = True
            else:
                self.health["waiting_for_readers"] = self.health.get("waiting_for_readers", 0) + 1
        return self._readers_ready

    def late_tolerance_ns(self, dt: float) -> int:
        """Parameter ``late_tolerance_s`` in ns; 0 (or no such parameter) = one sample time ``dt`` (s)."""
        tol = float(self.p("late_tolerance_s")) if self.has_parameter("late_tolerance_s") else 0.0
        return round((tol if tol > 0 else dt) * 1e9)

    def time_jumped_back(self, ns: int, last_ns: int) -> None:
        """An input stamped ``ns`` (ns) came after ``last_ns`` (ns), the rule counted it: log it and
        WARN (the node resets its own state); the WARN clears after :data:`TIME_JUMP_WARN_S`
        without one."""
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

