"""``bag_recorder_node``: records the experiment's topics into a rosbag2 bag (rosbags writer).

Thin shell over :class:`pcatmd_sim.bags.writer.BagWriter`. Every topic is subscribed with
``raw=True``, so the CDR bytes rclpy received are written as they are (no deserialise/serialise
round trip); the message definitions come from the Jazzy typestore. A message's bag time is the
node clock when it arrived: sim time with ``use_sim_time:=true`` (lock-step), else the system
clock.

Parameters (``ros2 param describe`` shows each with its unit and range):
    output (str, required): bag directory to create; an existing non-empty one is refused.
    storage_id (str): ``mcap`` (default) or ``sqlite3``.
    topics (string[]): topic names; relative ones are resolved in the node's namespace (and
        remapped as any topic of the node), absolute ones taken as they are. Default: the topic
        contract of docs/topics.md (relative) plus ``/diagnostics``.
    topic_types (string[]): ``name=pkg/msg/Type`` overrides. Otherwise a contract topic gets its
        contract type at once (so the recorder is subscribed before the plant starts) and any other
        topic's type is taken from the graph when a publisher appears.
    flush_interval_s (float, s): longest time between durable flushes (default 1.0).
    qos_depth (int): subscription history depth; 0 (default) = 1000 in real time and
        LOCKSTEP_DEPTH with ``use_sim_time:=true`` (lock-step: the loop does not wait for the
        recorder, so a recorder whose callbacks fall behind keeps its backlog instead of losing it).
    progress_file (str): where to keep, once a second, the count of run messages written
        (``/diagnostics`` aside); the launcher waits for the recorder while it grows
        (pcatmd_sim.experiment.recorder_drain). '' (default) = none.
    exit_on_run_end (bool): finish the bag and exit once the plant announced the end of the run
        (``run_finished`` / ``run_aborted``), the bag holds every ``structure/response`` sample
        ``run_finished`` says the plant played (when that topic is recorded), and the topics
        (``/diagnostics`` aside) have been quiet for 0.5 s. A recorder still taking its backlog
        keeps going; one that has had no new sample for 5 s while some are missing gives up and
        says how many the bag lacks.
        experiment/events is then recorded even if ``topics`` leaves it out.
    executor (str): ``events`` (default) or ``single``.

The run metadata comes from the plant (``experiment/run_metadata``, transient-local, so it is
there whichever of the two started first): it is written to the bag as that topic's message and
into metadata.yaml custom_data ``pcatmd.run_metadata``, so ``pcatmd analyze`` needs nothing else.
The gains the controller ran come from it the same way (``atmd/applied_gains``, transient-local:
each gain set with the sample it took effect at), so a ``ros2 param set`` during the run is in the
bag too.

Shutdown: Ctrl-C or SIGTERM finish the bag (index + metadata.yaml). After SIGKILL the bag holds
everything up to the last flush; ``pcatmd analyze`` reads it and says from when data may be missing.
``/diagnostics`` is global, so the statuses of pcatmd nodes in other namespaces (another run in the
same domain) are left out, counted (``other_namespace_statuses_dropped``, the final log line);
statuses that are not a pcatmd node's are kept (a DiagnosticArray does not say who sent it).
Messages received vs written are counted per topic; a difference is reported on /diagnostics, in the
final log line and as a ``message_loss`` event in the bag.
"""

from __future__ import annotations

import importlib
import json
import re
import sys
import time

from pcatmd_control.errors import PcatmdError
from pcatmd_control.graph.topic_names import atmd_topic, is_applied_gains_topic, own_topic_key
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.base import PcatmdNode, run_end_event
from pcatmd_control.nodes.diagnostics import ERROR, OK, WARN
from pcatmd_control.nodes.qos import (
    APPLIED_GAINS_QOS,
    APPLIED_GAINS_TOPIC,
    EVENTS_QOS,
    EVENTS_TOPIC,
    METADATA_QOS,
    RUN_METADATA_TOPIC,
    command_qos,
    writer_qos,
)
from pcatmd_control.nodes.spin import spin_node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pcatmd_msgs_json import SchemaError, decode, event
from pcatmd_sim.bags.writer import METADATA_KEY, STORAGES, BagWriter, bag_qos
from pcatmd_sim.experiment.recorder_drain import write_progress

#: topic (relative to the namespace) -> type, from docs/topics.md.
CONTRACT_TOPICS: dict[str, str] = {
    "ground/acceleration": "sensor_msgs/msg/Imu",
    "floor3/acceleration": "sensor_msgs/msg/Imu",
    "floor3/acceleration/filtered": "sensor_msgs/msg/Imu",
    "atmd/joint_states": "sensor_msgs/msg/JointState",
    "atmd/force_command": "sensor_msgs/msg/JointState",
    "atmd/velocity_reference": "sensor_msgs/msg/JointState",
    "structure/response": "sensor_msgs/msg/JointState",
    EVENTS_TOPIC: "std_msgs/msg/String",
    RUN_METADATA_TOPIC: "std_msgs/msg/String",
    APPLIED_GAINS_TOPIC: "std_msgs/msg/String",
}
GLOBAL_TOPICS: dict[str, str] = {
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}
DEFAULT_TOPICS = [*CONTRACT_TOPICS, "/diagnostics"]
#: A pcatmd node's /diagnostics status is named "pcatmd: <its full name>" (nodes/diagnostics.py).
STATUS_PREFIX = "pcatmd: "
#: With exit_on_run_end: once the run has ended and the bag holds every sample the plant says it
#: played, close when nothing arrived for this long (s) ...
QUIET_S = 0.5
#: ... or at the latest this long (s) after that (other nodes' /diagnostics may never be quiet).
RUN_END_MAX_S = 5.0
#: While samples the plant played are still missing, wait as long as they keep coming (a loaded
#: recorder works through its backlog); none for this long (s) and they are lost: close and say so.
GIVE_UP_S = 5.0
#: The topic whose messages are counted against the plant's played samples (one per sample k: the
#: ground truth ``pcatmd analyze`` evaluates).
SAMPLES_TOPIC = "structure/response"

S = prm.ParamSpec
PARAMS = (
    S("output", "", "str", "bag directory to create (required); an existing non-empty one is refused"),
    S("storage_id", "mcap", "str", "rosbag2 storage plugin", choices=tuple(STORAGES)),
    S("topics", DEFAULT_TOPICS, "str[]", "topics to record; relative names are resolved in the node's "
      "namespace, absolute ones taken as they are"),
    S("topic_types", [], "str[]", "'name=pkg/msg/Type' for topics whose type is not in the contract "
      "(otherwise taken from the graph once a publisher appears)"),
    S("flush_interval_s", 1.0, "double", "longest time between durable flushes (s): what a SIGKILL can "
      "lose", low=0.0, high=3600.0),
    S("qos_depth", 0, "int", "subscription history depth (messages); 0 = 1000 in real time, "
      "100000 with use_sim_time (lock-step)", low=0, high=1_000_000),
    prm.EXIT_ON_RUN_END,
    S("progress_file", "", "str", "file to keep the count of run messages written in, once a second "
      "(/diagnostics aside): the launcher waits while it grows; '' = none"),
)


#: Recorder history in real time (messages): a flush pause of a second at 200 Hz is 200 per topic.
REALTIME_RECORDER_DEPTH = 1000
#: Lock-step recorder history (messages): the plant paces itself on the controller, not on the
#: recorder, and runs 10-25x real time, so a recorder whose Python callbacks fall behind must
#: hold the whole backlog (a depth of 1000 loses samples of a 12000-sample run; `pcatmd
#: benchmark ros` counts them).
#: Reliable readers acknowledge on receipt (Fast DDS's own threads), so a deep reader history is
#: what keeps the backlog; it grows only as far as the backlog does.
LOCKSTEP_DEPTH = 100_000


def _one_atmd_name(rel: str) -> str:
    """A relative topic name as the one-ATMD contract names it: an ATMD's topic inside its
    namespace ``atmd_<name>/`` (several ATMDs: ``atmd_floor8/force_command``) as the one-ATMD
    name (``atmd/force_command``, :mod:`pcatmd_control.graph.topic_names`), any floor's
    ``floor<j>/...`` as ``floor3/...``; other names as they are."""
    own = re.match(r"^atmd_[A-Za-z][A-Za-z0-9_]*/(.+)$", rel)
    if own:
        key = own_topic_key(own.group(1))
        return atmd_topic(key, 3) if key else own.group(1)
    return re.sub(r"^floor\d+/", "floor3/", rel)


def contract_type(rel: str | None) -> str | None:
    """The contract type of a relative topic name (:func:`_one_atmd_name`); None when the name is
    not in the contract."""
    if rel is None:
        return None
    return CONTRACT_TOPICS.get(_one_atmd_name(rel))


def default_topics(namespace: str) -> dict[str, str]:
    """The default topic list, resolved in ``namespace``, with its types."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    out = {f"{ns}/{rel}": typ for rel, typ in CONTRACT_TOPICS.items()}
    out["/diagnostics"] = GLOBAL_TOPICS["/diagnostics"]
    return out


def contract_offered_qos(rel: str, clock: str) -> QoSProfile | None:
    """What pcatmd's writer of topic ``rel`` (relative to the run's namespace; ``/diagnostics``,
    ``/clock`` absolute) offers in ``clock`` mode; None for a topic that is not in the contract."""
    base = _one_atmd_name(rel)
    if base == RUN_METADATA_TOPIC:
        return METADATA_QOS
    if base == APPLIED_GAINS_TOPIC:
        return APPLIED_GAINS_QOS
    if base == EVENTS_TOPIC:
        return EVENTS_QOS
    if rel == "/diagnostics":
        return QoSProfile(depth=10)
    if rel == "/clock":
        return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
    if base in ("atmd/force_command", "atmd/velocity_reference"):
        return command_qos(clock)
    if contract_type(rel) is not None:
        return writer_qos(clock)
    return None


def rclpy_bag_qos(q: QoSProfile):
    """An rclpy QoS profile as the bag's offered-QoS entry (:func:`pcatmd_sim.bags.writer.bag_qos`)."""
    return bag_qos(int(q.history), int(q.depth), int(q.reliability), int(q.durability),
                   q.deadline.nanoseconds, q.lifespan.nanoseconds, int(q.liveliness),
                   q.liveliness_lease_duration.nanoseconds, bool(q.avoid_ros_namespace_conventions))


def msg_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Type``."""
    try:
        pkg, sub, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{sub}"), name)
    except (ValueError, ImportError, AttributeError):
        raise PcatmdError(f"topic_types: cannot import message type {msgtype!r}") from None


class BagRecorderNode(PcatmdNode):
    PARAMS = PARAMS

    def __init__(self, **kwargs) -> None:
        super().__init__("bag_recorder_node", **kwargs)
        self.output = self.p("output")
        if not self.output:
            raise PcatmdError("output: the bag directory to create is required (-p output:=DIR)")
        storage = self.p("storage_id")
        flush_s = float(self.p("flush_interval_s"))
        self.depth = int(self.p("qos_depth")) or (
            LOCKSTEP_DEPTH if self.get_parameter("use_sim_time").value else REALTIME_RECORDER_DEPTH)
        ns = self.get_namespace().rstrip("/")
        self.types: dict[str, str | None] = {}
        for name in self.p("topics"):
            resolved = self.resolve_topic_name(name)
            rel = resolved[len(ns) + 1:] if resolved.startswith(ns + "/") else None
            self.types[resolved] = contract_type(rel) or CONTRACT_TOPICS.get(name) or \
                GLOBAL_TOPICS.get(resolved)
        for item in self.p("topic_types"):
            name, sep, typ = item.partition("=")
            if not sep or typ.count("/") != 2:
                raise PcatmdError(f"topic_types: {item!r} is not 'name=pkg/msg/Type'")
            self.types[self.resolve_topic_name(name.strip())] = typ.strip()
        self.events_topic = self.resolve_topic_name(EVENTS_TOPIC)
        if self.p("exit_on_run_end"):  # the end of the run is announced there: always recorded then
            self.types.setdefault(self.events_topic, CONTRACT_TOPICS[EVENTS_TOPIC])
        self.metadata_topic = self.resolve_topic_name(RUN_METADATA_TOPIC)
        self.samples_topic = self.resolve_topic_name(SAMPLES_TOPIC)
        self.run_id = "unknown"
        self.exit_when_run_ends = bool(self.p("exit_on_run_end"))
        self.progress_file = self.p("progress_file")
        self._run_end_at: float | None = None
        #: samples the plant played (its run_finished event), None = not announced (yet)
        self.played_samples: int | None = None
        self._complete_at: float | None = None  # when the bag first held every played sample
        self._last_msg = time.monotonic()
        self._last_sample = self._last_msg

        self.bag = BagWriter(self.output, storage, flush_s).open()
        self.received: dict[str, int] = {}
        self.written: dict[str, int] = {}  # received messages written (the recorder's own events excluded)
        self.write_errors: dict[str, int] = {}
        #: messages received and deliberately not written: /diagnostics arrays holding only other
        #: namespaces' pcatmd statuses (not a loss)
        self.dropped: dict[str, int] = {}
        #: /diagnostics statuses of pcatmd nodes outside this recorder's namespace, left out
        self.foreign_statuses = 0
        ns = self.get_namespace().rstrip("/")
        self._own_prefix = f"{STATUS_PREFIX}{ns}/"
        self._subs: dict[str, object] = {}
        self.closed = False
        try:
            for name, typ in list(self.types.items()):
                if typ is not None:
                    self._subscribe(name, typ)
        except BaseException:
            self.bag.close()
            raise
        self._graph_timer = self.create_steady_timer(0.2, self._resolve_from_graph)
        self.create_steady_timer(min(max(flush_s, 0.05), 0.5), self.bag.flush_if_due)
        self.create_steady_timer(1.0, self._beat)
        if self.exit_when_run_ends:
            self.create_steady_timer(0.05, self._check_run_end_quiet)
        self.health.update(output=self.output, storage=storage)
        self.set_status(OK, f"recording {len(self._subs)}/{len(self.types)} topics")
        self.get_logger().info(f"recording {sorted(self.types)} to {self.output} ({storage})")

    # -- subscriptions ------------------------------------------------------------------
    def _qos(self, name: str) -> QoSProfile:
        """Reliable unless a publisher offers only best effort (a reliable reader would not match);
        the run metadata and the controllers' applied gains transient-local (published before we
        may have started)."""
        if name == self.metadata_topic:
            return METADATA_QOS
        if is_applied_gains_topic(name):  # every gain set since the controller started
            return APPLIED_GAINS_QOS
        reliability = ReliabilityPolicy.RELIABLE
        try:
            infos = self.get_publishers_info_by_topic(name)
        except Exception:  # graph query failures just keep the default
            infos = []
        if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            reliability = ReliabilityPolicy.BEST_EFFORT
        return QoSProfile(reliability=reliability, history=HistoryPolicy.KEEP_LAST, depth=self.depth)

    def _offered_qos(self, name: str) -> list:
        """The QoS the publishers of ``name`` offer, for the bag's metadata (a replay offers them
        again: transient-local metadata, the command writers' liveliness): those on the graph,
        else what pcatmd's own writer of a contract topic offers (:func:`contract_offered_qos`)."""
        try:
            profiles = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
        except Exception:  # graph query failures: fall back to the contract
            profiles = []
        if not profiles:
            ns = self.get_namespace().rstrip("/")
            rel = name[len(ns) + 1:] if name.startswith(ns + "/") else name
            lockstep = bool(self.get_parameter("use_sim_time").value)
            known = contract_offered_qos(rel, "lockstep" if lockstep else "realtime")
            profiles = [known] if known is not None else []
        return [rclpy_bag_qos(q) for q in profiles]

    def _subscribe(self, name: str, msgtype: str) -> None:
        cls = msg_class(msgtype)
        self.bag.add_topic(name, msgtype, self._offered_qos(name))
        self.received.setdefault(name, 0)
        self.written.setdefault(name, 0)
        self.write_errors.setdefault(name, 0)
        self.dropped.setdefault(name, 0)
        is_events = name == self.events_topic
        is_metadata = name == self.metadata_topic
        is_samples = name == self.samples_topic
        # The nodes' 1 Hz status beats are not run data: a topic set that is quiet but for them is
        # quiet (several nodes beating kept it from ever being 0.5 s quiet).
        is_beat = name == "/diagnostics"
        clock = self.get_clock()

        def callback(data: bytes, name: str = name) -> None:
            self.received[name] += 1
            if not is_beat:
                self._last_msg = time.monotonic()
            if is_samples:
                self._last_sample = self._last_msg
            if self.closed:
                self.write_errors[name] += 1
                return
            if is_beat:
                own = self._own_diagnostics(data)
                if own is None:
                    self.dropped[name] += 1
                    return
                data = own
            try:
                self.bag.write(name, clock.now().nanoseconds, data)
            except Exception as err:  # counted and reported; never kills the recorder
                self.write_errors[name] += 1
                if self.write_errors[name] == 1:
                    self.get_logger().error(f"{name}: write failed: {err}")
                return
            self.written[name] += 1
            if is_metadata:
                self._take_metadata(data)
            elif is_events and self._run_end_at is None and run_end_event(_string_of(data)):
                self._run_end_at = time.monotonic()
                self.played_samples = _played_samples(_string_of(data))

        qos = self._qos(name)
        if qos.reliability == ReliabilityPolicy.RELIABLE and qos.durability == DurabilityPolicy.VOLATILE:
            # Reliable while every writer is; best effort from the first best-effort writer on (a
            # driver started after the recorder), as the loop's readers (LoopReader).
            self._subs[name] = self.create_loop_subscription(cls, name, callback, qos=qos)
        else:
            self._subs[name] = self.create_subscription(cls, name, callback, qos, raw=True)
        self.types[name] = msgtype

    def _own_diagnostics(self, data: bytes) -> bytes | None:
        """``/diagnostics`` is global: another run in the domain (another namespace) publishes its
        node statuses there too. Keep the statuses of pcatmd nodes in this recorder's namespace
        (and its children: the ATMDs' ``atmd_<name>/``) and any status that is not a pcatmd node's
        (a lab's own driver: a DiagnosticArray does not say which namespace published it); drop
        the other pcatmd namespaces' statuses. The bytes as they came when nothing is dropped;
        None when nothing is left."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message, serialize_message

        try:
            arr = deserialize_message(data, DiagnosticArray)
        except Exception:  # not ours to judge: record it as it came
            return data
        keep = [st for st in arr.status if not st.name.startswith(STATUS_PREFIX)
                or st.name.startswith(self._own_prefix)]
        if len(keep) == len(arr.status):
            return data
        self.foreign_statuses += len(arr.status) - len(keep)
        if not keep:
            return None
        arr.status = keep
        return bytes(serialize_message(arr))

    def _take_metadata(self, data: bytes) -> None:
        """The plant's run metadata: into metadata.yaml custom_data (the bag then stands alone)."""
        text = _string_of(data)
        try:
            md = decode(text, "run_metadata")
        except SchemaError as err:
            self.get_logger().error(f"{self.metadata_topic}: not a run_metadata payload ({err}); not stored")
            return
        self.run_id = md["run_id"]
        self.bag.set_custom_data(METADATA_KEY, text)
        self.bag.flush()  # the metadata survives even an early SIGKILL
        self.health["run_id"] = self.run_id

    def _resolve_from_graph(self) -> None:
        pending = [n for n, t in self.types.items() if n not in self._subs]
        if not pending:
            self._graph_timer.cancel()
            return
        graph = dict(self.get_topic_names_and_types())
        for name in pending:
            if graph.get(name):
                try:
                    self._subscribe(name, graph[name][0])
                except PcatmdError as err:
                    self.get_logger().error(str(err))
                    self.types.pop(name, None)

    def missing_samples(self) -> int | None:
        """Samples the plant said it played that the bag does not hold (None: unknown -- no
        ``run_finished`` with a count yet, or ``structure/response`` not recorded)."""
        if self.played_samples is None or self.samples_topic not in self.written:
            return None
        return max(0, self.played_samples - self.written[self.samples_topic])

    def _check_run_end_quiet(self) -> None:
        """exit_on_run_end: close the bag once the run has ended and every played sample is in
        (a fixed wait after the end cut a loaded recorder's backlog: 41 of 400 samples lost)."""
        if self._run_end_at is None or self.finished:
            return
        now = time.monotonic()
        missing = self.missing_samples()
        if missing:
            # Still draining: wait while samples keep coming; none for GIVE_UP_S: they are lost.
            if now - max(self._last_sample, self._run_end_at) >= GIVE_UP_S:
                self.get_logger().warning(
                    f"the run has ended but the bag lacks {missing} of the {self.played_samples} samples "
                    f"the plant played (none arrived for {GIVE_UP_S:g} s): closing it (exit_on_run_end)")
                self.finished = True
            return
        if self._complete_at is None:
            self._complete_at = now
        if now - self._last_msg >= QUIET_S or now - self._complete_at >= RUN_END_MAX_S:
            self.get_logger().info("the run has ended: closing the bag (exit_on_run_end)")
            self.finished = True

    # -- health -------------------------------------------------------------------------
    def loss(self) -> dict[str, int]:
        """Messages received but not written, per topic (those dropped on purpose aside)."""
        return {n: r - self.written[n] - self.dropped[n] for n, r in self.received.items()
                if r != self.written[n] + self.dropped[n]}

    def _beat(self) -> None:
        if self.progress_file:
            write_progress(self.progress_file, sum(w for n, w in self.written.items() if n != "/diagnostics"))
        lost = self.loss()
        self.health.update(
            received=sum(self.received.values()), written=sum(self.written.values()),
            flushes=self.bag.flushes, waiting_for=[n for n in self.types if n not in self._subs],
            lost=lost, other_namespace_statuses_dropped=self.foreign_statuses)
        if lost:
            self.set_status(ERROR, f"messages lost: {lost}")
        elif len(self._subs) < len(self.types):
            self.set_status(WARN, f"recording {len(self._subs)}/{len(self.types)} topics (waiting for types)")
        else:
            self.set_status(OK, f"recording {len(self._subs)} topics")
        self.publish_diagnostics()

    # -- shutdown -----------------------------------------------------------------------
    def finish(self) -> None:
        """Write the final events and close the bag (index, metadata.yaml). Idempotent."""
        if self.closed:
            return
        self.closed = True
        lost = self.loss()
        missing = self.missing_samples()
        counts = {n: {"received": r, "written": self.written[n]} for n, r in self.received.items()}
        for n, d in self.dropped.items():
            if d:
                counts[n]["dropped_other_namespaces"] = d
        details: dict = {"counts": counts}
        if self.played_samples is not None:
            details["played_samples"] = self.played_samples
        t = self.get_clock().now().nanoseconds
        try:
            if self.events_topic not in self.bag.topics:
                self.bag.add_topic(self.events_topic, "std_msgs/msg/String")
            if lost:
                self.bag.write(self.events_topic, t, _string_cdr(event(
                    "message_loss", self.run_id, source="bag_recorder_node", details={"lost": lost})))
            self.bag.write(self.events_topic, t, _string_cdr(event(
                "recorder_stopped", self.run_id, source="bag_recorder_node", details=details)))
        finally:
            self.bag.close()
        total_r, total_w = sum(self.received.values()), sum(self.written.values())
        line = (f"bag {self.output} closed: {total_r} messages received, {total_w} written "
                f"(+{sum(self.bag.counts.values()) - total_w} recorder events)")
        line += f"; LOST {lost}" if lost else "; no loss"
        if self.foreign_statuses:
            line += (f"; {self.foreign_statuses} /diagnostics statuses of pcatmd nodes outside "
                     f"{self._own_prefix[len(STATUS_PREFIX):]} left out")
        if missing:
            line += (f"; SHORT: {self.samples_topic} holds {self.played_samples - missing} of the "
                     f"{self.played_samples} samples the plant played ({missing} missing)")
        (self.get_logger().warning if lost or missing else self.get_logger().info)(line)

    def destroy_node(self) -> None:
        try:
            if hasattr(self, "bag"):
                self.finish()
        finally:
            super().destroy_node()


def _string_cdr(text: str) -> bytes:
    """CDR of std_msgs/String (what rclpy would serialise), for messages the recorder writes itself."""
    raw = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw


def _played_samples(text: str) -> int | None:
    """The number of samples a ``run_finished`` payload says the plant played (its
    ``details.samples``), None for ``run_aborted`` or a payload without it."""
    try:
        obj = json.loads(text)
        n = obj["details"]["samples"] if obj.get("event") == "run_finished" else None
    except (ValueError, KeyError, TypeError):
        return None
    return int(n) if isinstance(n, int) and not isinstance(n, bool) and n >= 0 else None


def _string_of(data: bytes) -> str:
    """The text of a little-endian CDR std_msgs/String (empty if it is not one)."""
    if data[:2] != b"\x00\x01" or len(data) < 8:
        return ""
    n = int.from_bytes(data[4:8], "little")
    return data[8:8 + max(0, n - 1)].decode("utf-8", errors="replace")


def main(args: list[str] | None = None) -> int:
    """Spin until Ctrl-C / SIGTERM / exit_on_run_end; the bag is finished in destroy_node.

    The shared node main: flag-only signal handlers, so a signal never invalidates the context
    under a running callback (rclpy's own handler did, and a diagnostics timer then failed to
    publish after SIGINT), and the parameter ``executor`` (EventsExecutor by default: several
    times the message rate of the Python SingleThreadedExecutor, docs/bags.md)."""
    return spin_node(BagRecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
