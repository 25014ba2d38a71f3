"""The topic contract's QoS (docs/topics.md): what every loop writer offers and every loop reader
asks for, in both clock modes, and the reader that follows its writers' reliability.

Lock-step must be lossless (reliable, deep histories: a slow recorder is resent what it missed);
real time keeps only the newest samples (a stalled node does not work through a backlog). The
non-per-floor names of the contract (``experiment/events``, ``experiment/run_metadata``,
``atmd/applied_gains``) stand here with their QoS.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from pcatmd_control.errors import PcatmdError

if TYPE_CHECKING:
    from pcatmd_control.nodes.base import PcatmdNode

#: Relative names of the topic contract (docs/topics.md) that are not per floor.
EVENTS_TOPIC = "experiment/events"
RUN_METADATA_TOPIC = "experiment/run_metadata"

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

