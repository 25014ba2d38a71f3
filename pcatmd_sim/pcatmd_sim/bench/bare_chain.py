"""A bare rclpy chain: the same-run baseline of ``pcatmd benchmark ros``. No pcatmd code.

Run as a script (``python bare_chain.py ROLE ...``), never imported through ``pcatmd_sim``, so
the processes load nothing but rclpy, the message packages, numpy (the source's arithmetic) and,
for the sink, rosbags -- what any plain rclpy program of this shape would load.

The topology has the hops, message types, QoS and executor of the project's force-mode
PCA-ATMD loop (``docs/topics.md``), so a ratio against it isolates what pcatmd adds::

    source --Imu  acc-----> relay --Imu filtered--> pair --JointState cmd--> source
    source --JointState joint-------------------->  pair

(plant -> filter_node -> phase_controller_node -> plant). Role ``relay_pair`` hosts the relay
and the pair in one process (the ``per-atmd`` launch's shape), ``composed`` all three. With
``--sink`` the source also
publishes what the plant publishes for a recorder (an Imu ``ground`` and a 4-joint JointState
``truth``), and a sink process records all six topics into an mcap bag with rosbags' plain
``Writer`` (the experiment's recorder does the same job).

Messages are ordinary rclpy message objects, built per publish. QoS: reliable, keep-last; for
publishers and the sink the project's ``writer_qos`` depth of the clock mode (``--pub-depth``:
100000 in lock-step, 1000 in real time), and for the loop subscriptions
whatever the project's nodes use in that clock mode (``--sub-depth``: 1000 in lock-step, the
newest 2 in real time once the nodes drop stale samples). Executor: ``events``
(rclpy.experimental.EventsExecutor, the nodes' default) or ``single``; each process spins
``spin_once(0.1)`` in a loop with flag-only SIGINT/SIGTERM handlers (as the project's nodes do).

Clock modes, as the plant's: ``lockstep`` publishes sample k and the next one when the command
stamped k arrives; ``realtime`` ticks a 200 Hz timer and counts a deadline miss when the answer to
sample k is not there at the next tick or came later than one period after its sample. Both
start like the plant: wait until the graph is connected (subscriber counts, + 0.3 s with a sink),
then send sample 0 (re-sent every 0.1 s until answered); throughput is timed from that first send
to the last answer. The source writes its figures as JSON to ``--result``.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, JointState


def _qos(depth: int) -> QoSProfile:
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=depth)


#: Publishers and the sink (the project's ``writer_qos``); loop subscriptions (its ``loop_qos`` of the
#: clock mode). ``--pub-depth`` / ``--sub-depth`` set them to what the project's nodes use (the
#: benchmark reads them from ``pcatmd_control.nodes.qos``).
QOS = _qos(1000)
SUB_QOS = _qos(1000)
TOPICS = {
    "acc": "floor3/acceleration",
    "filtered": "floor3/acceleration/filtered",
    "joint": "atmd/joint_states",
    "cmd": "atmd/force_command",
    "ground": "ground/acceleration",
    "truth": "structure/response",
}
TYPES = {
    "acc": "sensor_msgs/msg/Imu",
    "filtered": "sensor_msgs/msg/Imu",
    "ground": "sensor_msgs/msg/Imu",
    "joint": "sensor_msgs/msg/JointState",
    "cmd": "sensor_msgs/msg/JointState",
    "truth": "sensor_msgs/msg/JointState",
}
HANDSHAKE_S = 0.1
SINK_START_DELAY_S = 0.3


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Relay(Node):
    """Imu in, Imu out with the same header (the filter's place)."""

    def __init__(self, ns: str, context) -> None:
        super().__init__("bare_relay", context=context)
        self.pub = self.create_publisher(Imu, f"{ns}/{TOPICS['filtered']}", QOS)
        self.create_subscription(Imu, f"{ns}/{TOPICS['acc']}", self.on_acc, SUB_QOS)
        self.state = 0.0

    def on_acc(self, msg: Imu) -> None:
        self.state = 0.9 * self.state + 0.1 * msg.linear_acceleration.x
        out = Imu()
        out.header = msg.header
        out.linear_acceleration.x = self.state
        self.pub.publish(out)


class Pair(Node):
    """Imu + JointState of the same stamp in, JointState out (the controller's place)."""

    def __init__(self, ns: str, context) -> None:
        super().__init__("bare_pair", context=context)
        self.pub = self.create_publisher(JointState, f"{ns}/{TOPICS['cmd']}", QOS)
        self.create_subscription(Imu, f"{ns}/{TOPICS['filtered']}", self.on_filtered, SUB_QOS)
        self.create_subscription(JointState, f"{ns}/{TOPICS['joint']}", self.on_joint, SUB_QOS)
        self.acc: dict[int, float] = {}
        self.vel: dict[int, float] = {}

    def on_filtered(self, msg: Imu) -> None:
        self.acc[_ns(msg.header.stamp)] = msg.linear_acceleration.x
        self.answer(msg.header)

    def on_joint(self, msg: JointState) -> None:
        self.vel[_ns(msg.header.stamp)] = msg.velocity[0]
        self.answer(msg.header)

    def answer(self, header) -> None:
        k = _ns(header.stamp)
        if k in self.acc and k in self.vel:
            u = 420.0 * (self.vel.pop(k) + 0.9 * self.acc.pop(k))
            for d in (self.acc, self.vel):  # drop what can never pair any more
                for old in [s for s in d if s < k]:
                    del d[old]
            out = JointState()
            out.header.stamp = header.stamp
            out.name = ["atmd3"]
            out.effort = [u]
            self.pub.publish(out)


class Source(Node):
    """The plant's place: publishes the samples, times the loop, counts deadline misses."""

    def __init__(self, ns: str, context, steps: int, clock: str, dt: float, sink: bool) -> None:
        super().__init__("bare_source", context=context)
        self.ns, self.steps, self.clock, self.dt, self.sink = ns, steps, clock, dt, sink
        p = {k: f"{ns}/{v}" for k, v in TOPICS.items()}
        self.pub_acc = self.create_publisher(Imu, p["acc"], QOS)
        self.pub_joint = self.create_publisher(JointState, p["joint"], QOS)
        self.pub_ground = self.create_publisher(Imu, p["ground"], QOS) if sink else None
        self.pub_truth = self.create_publisher(JointState, p["truth"], QOS) if sink else None
        self.create_subscription(JointState, p["cmd"], self.on_cmd, SUB_QOS)
        rec = int(sink)
        self.wait = {p["acc"]: 1 + rec, p["joint"]: 1 + rec, p["filtered"]: 1 + rec, p["cmd"]: 1 + rec}
        if sink:
            self.wait.update({p["ground"]: 1, p["truth"]: 1})
        self.t_created = time.monotonic()
        self.ready_at: float | None = None
        self.k = 0
        self.z = np.zeros(8)  # a small state the samples come from (the plant integrates its model)
        self.A = 0.99 * np.eye(8)
        self.sent: dict[int, float] = {}
        self.latency = np.full(steps, np.nan)
        self.sent_wall = np.full(steps, np.nan)  # first publish of each sample (monotonic, s)
        self.answered = -1  # newest sample answered
        self.started = False
        self.t_start = 0.0
        self.t_end = 0.0
        self.resends = 0
        self.misses = 0
        self.next_resend = math.inf
        self.done = False
        self.timer = self.create_timer(0.005 if clock == "lockstep" else dt, self.tick)

    def connected(self) -> bool:
        return all(self.count_subscribers(t) >= n for t, n in self.wait.items())

    def publish(self, k: int, resend: bool = False) -> None:
        sec, nsec = divmod(round(k * self.dt * 1e9), 1_000_000_000)
        if not resend:
            self.z = self.A @ self.z + 0.01 * math.sin(0.01 * k)
        self.sent[k] = time.monotonic()
        if not resend:
            self.sent_wall[k] = self.sent[k]
        a = Imu()
        a.header.stamp.sec, a.header.stamp.nanosec = sec, nsec
        a.header.frame_id = "floor3"
        a.linear_acceleration.x = float(self.z[0])
        self.pub_acc.publish(a)
        j = JointState()
        j.header.stamp = a.header.stamp
        j.name = ["atmd3"]
        j.position, j.velocity, j.effort = [float(self.z[1])], [float(self.z[2])], [float(self.z[3])]
        self.pub_joint.publish(j)
        if self.sink and not resend:
            g = Imu()
            g.header.stamp = a.header.stamp
            g.header.frame_id = "table"
            g.linear_acceleration.x = float(self.z[4])
            self.pub_ground.publish(g)
            t = JointState()
            t.header.stamp = a.header.stamp
            t.name = ["floor1", "floor2", "floor3", "atmd3"]
            t.position = self.z[:4].tolist()
            t.velocity = self.z[4:].tolist()
            t.effort = [*self.z[:3].tolist(), math.nan]
            self.pub_truth.publish(t)

    def tick(self) -> None:
        now = time.monotonic()
        if self.done:
            return
        if not self.started:
            if self.ready_at is None and self.connected():
                self.ready_at = now
            delay = SINK_START_DELAY_S if self.sink else 0.0
            if self.ready_at is not None and now - self.ready_at >= delay:
                self.started = True
                self.t_start = now
                self.publish(0)
                self.next_resend = now + HANDSHAKE_S
            return
        if self.answered < 0:  # handshake: re-send sample 0 until the loop answers it
            if now >= self.next_resend:
                self.resends += 1
                self.publish(0, resend=True)
                self.next_resend = now + HANDSHAKE_S
            return
        if self.clock != "realtime":
            return
        k = self.k  # the sample the command must answer
        if self.answered == k:
            if self.latency[k] > self.dt:
                self.misses += 1  # there by this tick, but later than one period after its sample
        else:
            self.misses += 1
        self.advance()

    def on_cmd(self, msg: JointState) -> None:
        k = round(_ns(msg.header.stamp) * 1e-9 / self.dt)
        sent = self.sent.pop(k, None)
        if sent is None or k >= self.steps or k <= self.answered:
            return
        self.latency[k] = time.monotonic() - sent
        self.answered = k
        if self.clock == "realtime":
            if k == 0:
                self.t_start = time.monotonic()  # the wall-clock schedule starts after the handshake
            return
        if k == self.k:
            self.advance()

    def advance(self) -> None:
        self.sent.pop(self.k - 200, None)
        self.k += 1
        if self.k >= self.steps:
            self.t_end = time.monotonic()
            self.done = True
            return
        self.publish(self.k)

    def result(self) -> dict:
        lat = self.latency[np.isfinite(self.latency)]
        wall = self.t_end - self.t_start
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: math.nan)
        return {
            "steps": self.steps,
            "clock": self.clock,
            "wall_time_s": wall,
            "steps_per_s": self.steps / wall if wall > 0 else math.nan,
            "latency_p50_s": pct(50),
            "latency_p99_s": pct(99),
            "latency_max_s": float(lat.max()) if lat.size else math.nan,
            "unanswered_samples": int(self.steps - lat.size),
            "deadline_misses": self.misses,
            "handshake_resends": self.resends,
            "connect_s": (self.ready_at or math.nan) - self.t_created,
            # per sample (s; null = never answered / never sent): the benchmark's quick segments
            "latency_s": [None if not math.isfinite(v) else float(v) for v in self.latency],
            "sent_wall_s": [None if not math.isfinite(v) else float(v) for v in self.sent_wall],
        }


class Sink(Node):
    """Records every topic of the chain (raw CDR bytes) into an mcap bag, like a recorder."""

    def __init__(self, ns: str, context, bag: str) -> None:
        super().__init__("bare_sink", context=context)
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.count = 0
        self.closed = False
        for key, rel in TOPICS.items():
            name, typ = f"{ns}/{rel}", TYPES[key]
            conn = self.writer.add_connection(name, typ, typestore=store)
            cls = Imu if typ.endswith("Imu") else JointState
            self.create_subscription(cls, name, lambda data, c=conn: self.write(c, data), QOS, raw=True)

    def write(self, conn, data: bytes) -> None:
        if not self.closed:
            self.writer.write(conn, time.time_ns(), data)
            self.count += 1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("role", choices=("source", "relay", "pair", "relay_pair", "sink", "composed"))
    ap.add_argument("--ns", required=True)
    ap.add_argument("--executor", choices=("events", "single"), default="events")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--sink", action="store_true", help="a sink is on the graph (source: wait for it)")
    ap.add_argument("--bag", default="", help="sink: the bag directory to create")
    ap.add_argument("--result", default="", help="source: write the figures here (JSON)")
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--pub-depth", type=int, default=1000, help="publisher / sink history depth")
    ap.add_argument("--sub-depth", type=int, default=1000, help="loop subscriptions' history depth")
    args = ap.parse_args(argv)
    global QOS, SUB_QOS
    QOS, SUB_QOS = _qos(args.pub_depth), _qos(args.sub_depth)
    stop: list[int] = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, frame: stop.append(signum))
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    if args.executor == "events":
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor(context=context)
    else:
        ex = SingleThreadedExecutor(context=context)
    nodes: list[Node] = []
    source = None
    try:
        if args.role in ("relay", "relay_pair", "composed"):
            nodes.append(Relay(args.ns, context))
        if args.role in ("pair", "relay_pair", "composed"):
            nodes.append(Pair(args.ns, context))
        if args.role in ("source", "composed"):
            source = Source(args.ns, context, args.steps, args.clock, args.dt, args.sink)
            nodes.append(source)
        if args.role == "sink":
            nodes.append(Sink(args.ns, context, args.bag))
        for n in nodes:
            ex.add_node(n)
        deadline = time.monotonic() + args.timeout
        while not stop and context.ok() and time.monotonic() < deadline:
            if source is not None and source.done:
                break
            ex.spin_once(timeout_sec=0.1)
        if source is not None and args.result:
            with open(args.result, "w") as f:
                json.dump(source.result(), f)
        return 0 if source is None or source.done else 3
    finally:
        for n in nodes:
            if isinstance(n, Sink):
                n.close()
        ex.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    sys.exit(main())
