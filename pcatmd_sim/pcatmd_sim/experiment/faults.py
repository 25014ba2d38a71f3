"""The fault table (issue 8, point 10): inject faults into short real-time runs of the PCA-ATMD
node set (one process per node, recorder on) and measure what the system did.

Every row is measured, none is assumed:

* **time to detect** (s): from the injection to the first sign, seen from outside, that the
  system noticed -- a ``fallback_passive`` event of the plant, a non-OK ``/diagnostics`` status of
  a node, the launcher seeing a process end, or (launcher faults) every process of the run gone;
* **what the system did**, from the run's own records (events, plant result, exit codes);
* **samples without a command** (``uncontrolled_samples``): samples the plant played without a
  fresh command from the controller, i.e. as the passive TMD (from the plant's ``controlled``
  history over the fault's window, or its ``passive_fallback_samples``); ``None`` where the plant
  left no such history (it was killed, or its launcher was);
* **samples missing from the bag** (``missing_from_bag``): samples the plant played (seen by the
  harness on ``structure/response``) whose stamps the bag does not hold; ``None`` where no bag
  was checked per sample;
* **bag readable**: metadata.yaml present and the bag opened by rosbags' ``AnyReader`` and by the
  ``mcap`` reader; for an unfinished bag, what ``pcatmd analyze`` reads and what opens after
  ``pcatmd bag repair``.

Five runs carry the ten rows: one loop run takes the controller/filter/sensor faults one after
the other (each waits for the system to settle before the next), the others one fault each.
The harness observes the graph with a hidden rclpy node (``/diagnostics``, the events topic, the
floor acceleration, the plant's ``structure/response``) and, for the sensor faults, publishes on
the floor acceleration topic itself, as a faulty sensor driver would.

Real-time runs stamp each sample with the plant node's clock (ROS time; issue 8, point 4), so a
stamp does not name a sample index. The harness names samples by their stamps and turns a stamp
into the plant's sample index k afterwards, from the bag: ``structure/response`` carries exactly
one message per sample (the plant's handshake re-sends of sample 0 go out on the loop topics
only) and the bag holds a run from its sample 0 on (the plant waits for the recorder), so k is
the stamp's rank among the bag's ``structure/response`` stamps.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcatmd_sim.experiment import processes
from pcatmd_sim.experiment.interlock_faults import ROWS as INTERLOCK_ROWS
from pcatmd_sim.experiment.stop_signals import StopSignals

DT = 0.005
#: The NaN sample is stamped this far (ns) ahead of the harness's clock when it is sent: ten
#: periods. In real time the filter drops a sample stamped at or before its last one as old, and
#: one older than a period on arrival as stale; stamped ahead, the NaN is newer than any real
#: sample the plant stamps before it arrives, and still fresh if it takes up to eleven periods.
#: (A rejected sample leaves the filter's last stamp alone: the real samples stamped before the
#: NaN's are not old.)
NAN_LEAD_NS = round(10 * DT * 1e9)
#: NaN injections tried at most: the filter's real-time input keeps the newest 2 samples, so a NaN
#: that waits behind two real ones in a busy filter's queue is overwritten unseen; the row's
#: ``attempts`` says how many it took (each waits NAN_WAIT_S for the filter's WARN).
NAN_ATTEMPTS = 4
NAN_WAIT_S = 1.5
#: The duplicate is tried on up to DUP_ATTEMPTS samples (each waits DUP_WAIT_S for the filter's
#: retransmissions counter on its 1 Hz /diagnostics); the row reports the last one tried.
DUP_ATTEMPTS = 4
DUP_WAIT_S = 2.5
#: How long the loop run waits for a restarted controller to take control (s): about 1 s on a
#: 2-core machine at load 4 (`ros2 run`, Python start-up, imports), more under heavier load.
RESTART_WAIT_S = 10.0
#: How long the loop run waits for control to come back after SIGCONT (s): 0.05 s measured at load
#: 5 (real-time readers keep the newest 2 samples); 0.7-2.1 s when they still queued 1000.
RESUME_WAIT_S = 5.0
#: Row keys in table order.
ROWS = ("controller_sigkill_restart", "controller_sigstop", "filter_sigkill", "plant_sigkill",
        "recorder_sigkill", "launcher_sigterm", "launcher_sigkill", "nan_sample",
        "duplicate_out_of_order", "second_node_set", "atmd_controller_sigkill",
        *INTERLOCK_ROWS)
#: The decentralisation row (issue 11): this bundled config's ATMD ``MULTI_VICTIM`` loses its
#: controller ``MULTI_KILL_S`` into a ``MULTI_SECONDS`` lock-step run (deterministic, so what the
#: loss cost is the difference with the offline run of every controller, nothing else).
MULTI_CONFIG = "sadek_10storey_3atmd.yaml"
MULTI_VICTIM = "floor9"
MULTI_KILL_S = 2.0
MULTI_SECONDS = 5.0


@dataclass
class FaultRow:
    """One measured row of the fault table (times in s)."""

    key: str
    fault: str
    detected_s: float | None
    detected_by: str
    action: str
    #: samples the plant played without a fresh command (the passive TMD); None = not known
    uncontrolled_samples: int | None
    #: samples the plant played that the bag does not hold; None = not counted for this row
    missing_from_bag: int | None
    bag: str
    details: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        return _jsonable(asdict(self))


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# --- observing the graph --------------------------------------------------------------------

class Observer:
    """A hidden node that records events, diagnostics (with their arrival time,
    ``time.monotonic()``) and the stamps of the samples the plant plays, and can publish on the
    floor acceleration topic (a faulty sensor).

    Samples are named by their stamps (ns): ``stamps`` holds the ``structure/response`` stamps
    seen, one per sample played; ``recent`` the newest real (finite, newer than any before) floor
    acceleration messages, for the hooks that re-publish them.
    """

    def __init__(self, namespace: str, floor: int = 3) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import String

        self._rclpy = rclpy
        self.namespace = namespace
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"_pcatmd_fault_observer_{os.getpid()}", context=self.context,
                                      start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1000)
        self.events: list[tuple[float, dict]] = []
        self.diags: list[tuple[float, str, int, str, dict[str, str]]] = []
        self.stamps: list[int] = []
        self.recent: deque[tuple[int, bytes]] = deque(maxlen=100)
        self.hooks: list[Callable[[int, bytes], bool]] = []
        topic = f"{namespace}/floor{floor}/acceleration"
        self.node.create_subscription(String, f"{namespace}/experiment/events", self._on_event, 100)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 100)
        self.node.create_subscription(Imu, topic, self._on_sample, qos, raw=True)
        self.node.create_subscription(JointState, f"{namespace}/structure/response", self._on_played, qos,
                                      raw=True)
        # The controller's commands, by stamp: best effort matches any writer's reliability.
        self.commanded: set[int] = set()
        self.node.create_subscription(
            JointState, f"{namespace}/atmd/force_command", self._on_command,
            QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                       depth=1000),
            raw=True)
        self.sensor = self.node.create_publisher(Imu, topic, qos)

    def _on_event(self, msg: Any) -> None:
        with contextlib.suppress(ValueError):
            self.events.append((time.monotonic(), json.loads(msg.data)))

    def _on_diag(self, msg: Any) -> None:
        now = time.monotonic()
        for st in msg.status:
            level = st.level if isinstance(st.level, int) else ord(st.level)
            self.diags.append((now, st.name, level, st.message, {kv.key: kv.value for kv in st.values}))

    @property
    def last_k(self) -> int:
        """Index of the newest sample seen, counted from the first one seen (the plant's k when
        the observer saw the run from its sample 0)."""
        return len(self.stamps) - 1

    @property
    def newest_ns(self) -> int:
        """Stamp (ns) of the newest real floor acceleration sample seen (-1: none yet)."""
        return self.recent[-1][0] if self.recent else -1

    def now_ns(self) -> int:
        """This node's clock (ns): ROS time, the plant's time base in real time."""
        return self.node.get_clock().now().nanoseconds

    def _on_played(self, raw: bytes) -> None:
        with contextlib.suppress(ValueError, struct.error):
            ns = _stamp_ns(raw)
            if not self.stamps or ns > self.stamps[-1]:
                self.stamps.append(ns)

    def _on_command(self, raw: bytes) -> None:
        with contextlib.suppress(ValueError, struct.error):
            self.commanded.add(_stamp_ns(raw))

    def _on_sample(self, raw: bytes) -> None:
        from pcatmd_control.nodes.imu_cdr import read_imu

        try:
            sec, nsec, x = read_imu(raw)
        except (ValueError, struct.error):
            return
        ns = sec * 1_000_000_000 + nsec
        # Only a real sample: newer than any before (not a duplicate, not old) and finite (a
        # NaN, a duplicate, an old sample are the harness's own injections, heard back).
        if ns > self.newest_ns and math.isfinite(x):
            self.recent.append((ns, bytes(raw)))
        self.hooks = [h for h in self.hooks if not h(ns, bytes(raw))]

    def spin_until(self, done: Callable[[], bool], timeout_s: float, stop: StopSignals | None = None) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if stop is not None:
                stop.check("fault table")
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def spin_for(self, seconds: float, stop: StopSignals | None = None) -> None:
        self.spin_until(lambda: False, seconds, stop)

    def event_after(self, t: float, name: str) -> float | None:
        """Arrival time of the first event ``name`` after ``t``."""
        return next((w for w, e in self.events if w >= t and e.get("event") == name), None)

    def diag_after(self, t: float, node: str, min_level: int = 1, text: str = "") -> float | None:
        """Arrival time of the first status of ``node`` (executable name) at ``min_level`` or
        worse (1 = WARN) after ``t`` whose message contains ``text``."""
        suffix = f"/{node}"
        return next((w for w, name, lvl, msg, _ in self.diags if w >= t and name.endswith(suffix)
                     and lvl >= min_level and text in msg), None)

    def diag_value(self, node: str, key: str) -> str | None:
        """The latest value of ``key`` reported by ``node``."""
        for _w, name, _lvl, _msg, values in reversed(self.diags):
            if name.endswith(f"/{node}") and key in values:
                return values[key]
        return None

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)


def _stamp_ns(raw: bytes) -> int:
    """Header stamp (ns) of a little-endian CDR message that starts with a std_msgs/Header."""
    if raw[:2] != b"\x00\x01":
        raise ValueError("not little-endian CDR")
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return sec * 1_000_000_000 + nsec


# --- the bag --------------------------------------------------------------------------------

def bag_stamps(bag: Path) -> np.ndarray:
    """Stamps (ns, int64, ascending, unique) of the structure samples in the bag (finished or
    recovered): one per sample played and recorded; a stamp's rank is its sample index k."""
    from pcatmd_sim.bags.reader import decode_joint_state, load_bag

    b = load_bag(bag)
    topic = next((t for n, t in b.topics.items() if n.endswith("/structure/response")), None)
    if topic is None or not len(topic):
        return np.empty(0, dtype=np.int64)
    return np.unique(decode_joint_state(topic)["stamp_ns"])


def readable_stamps(bag: Path) -> np.ndarray:
    """:func:`bag_stamps`, or none if the bag is missing or unreadable (its cell says why)."""
    from pcatmd_sim.bags.reader import BagError

    try:
        return bag_stamps(bag)
    except BagError:
        return np.empty(0, dtype=np.int64)


def bag_samples(bag: Path) -> int:
    """Structure samples in the bag (finished or recovered), unique stamps."""
    return int(bag_stamps(bag).size)


def sample_index(stamps: np.ndarray, ns: int) -> int:
    """Sample index k of stamp ``ns`` (ns) given the run's sample stamps from its sample 0
    (:func:`bag_stamps`): the rank of the stamp, or for a stamp between two samples (an injected
    one) the index of the next sample."""
    return int(np.searchsorted(stamps, ns, side="left"))


def played_count(obs: Observer, stamps: np.ndarray, n_seen: int | None = None) -> int:
    """Samples played up to the observer's ``n_seen``-th (default: all it saw): those before the
    first it saw (from the bag, which holds the run from its sample 0) plus those it saw."""
    n = len(obs.stamps) if n_seen is None else n_seen
    return (sample_index(stamps, obs.stamps[0]) if obs.stamps else 0) + n


def lost_from_bag(obs: Observer, stamps: np.ndarray) -> int:
    """Samples the observer saw played whose stamps the bag does not hold."""
    return int(np.count_nonzero(~np.isin(np.asarray(obs.stamps, dtype=np.int64), stamps)))


def missing_in_windows(seen_ns: Any, bag_ns: np.ndarray, marks: dict[str, int]) -> dict[str, int]:
    """Per fault of one run: samples the harness saw played (``seen_ns``, stamps in ns) within the
    fault's window whose stamps the bag (``bag_ns``) does not hold. ``marks``: each fault's first
    stamp (ns); a window runs from its fault's mark to the next fault's (the last one to the end)."""
    seen = np.asarray(seen_ns, dtype=np.int64)
    absent = ~np.isin(seen, np.asarray(bag_ns, dtype=np.int64))
    order = sorted(marks, key=marks.get)  # type: ignore[arg-type]
    out = {}
    for i, key in enumerate(order):
        inside = seen >= marks[key]
        if i + 1 < len(order):
            inside &= seen < marks[order[i + 1]]
        out[key] = int(np.count_nonzero(inside & absent))
    return out


def third_party_open(bag: Path) -> tuple[bool, str]:
    """(opens, why not): rosbags' AnyReader and the ``mcap`` reader both read every message."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            for _ in reader.messages():
                pass
    except Exception as err:  # the reader's own failure is the finding
        return False, f"AnyReader: {type(err).__name__}"
    for f in bag.glob("*.mcap"):
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        try:
            with f.open("rb") as fh:
                for _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                    pass
        except Exception as err:
            return False, f"mcap: {type(err).__name__}"
    return True, ""


def bag_status(bag: Path, repair: bool = True) -> tuple[str, dict[str, Any]]:
    """The 'bag readable' cell and its facts; an unfinished bag is repaired (in place)."""
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.bags.reader import BagError

    facts: dict[str, Any] = {"metadata_yaml": (bag / "metadata.yaml").is_file()}
    try:
        facts["samples_in_bag"] = bag_samples(bag)
        load_run(bag)
        facts["analyze"] = "ok"
    except BagError as err:
        facts["analyze"] = str(err)
    ok, why = third_party_open(bag)
    facts["third_party"] = ok or why
    if facts["metadata_yaml"] and ok:
        return "yes (metadata.yaml; AnyReader, mcap)", facts
    if facts["metadata_yaml"] or not repair:
        return f"no ({why})", facts
    from pcatmd_sim.bags.repair import repair_bag

    try:
        facts["repair"] = repair_bag(bag).line()
    except BagError as err:
        facts["repair"] = str(err)
        return f"no metadata.yaml; analyze: {facts['analyze']}; repair failed", facts
    ok2, why2 = third_party_open(bag)
    facts["third_party_after_repair"] = ok2 or why2
    analyze = "pcatmd analyze reads it" if facts["analyze"] == "ok" else f"analyze: {facts['analyze']}"
    return (f"unfinished ({why}); {analyze}; after `pcatmd bag repair`: "
            + ("AnyReader, mcap" if ok2 else why2)), facts


# --- the runs -------------------------------------------------------------------------------

@dataclass
class Settings:
    """What every fault run shares."""

    config: str
    out: Path
    mode: str = "installed"
    ros2: str | bool | None = None
    gains: tuple[float, float] | None = None

    def record(self, seconds: float) -> np.ndarray:
        from pcatmd_control.config.specimen import load_specimen

        from pcatmd_sim.ground_motions import load_record

        xg = load_record("el_centro", pga_gal=65, dt=load_specimen(self.config).dt).accel
        return np.asarray(xg[: round(seconds / DT)], dtype=float)

    def metadata(self, case: str, seconds: float) -> str:
        from pcatmd_control.config.specimen import load_specimen

        from pcatmd_sim.experiment.single_run import metadata_json
        from pcatmd_sim.ground_motions import load_record

        spec = load_specimen(self.config)
        gm = load_record("el_centro", pga_gal=65, dt=spec.dt)
        return metadata_json({"case": case, "config": self.config, "clock": "realtime",
                               "duration_s": seconds, "run_id": f"faults-{case}-{uuid.uuid4().hex[:6]}"},
                              spec, gm, self.gains)


def graph_run(s: Settings, name: str, seconds: float, **kw: Any):
    from pcatmd_sim.experiment.launcher import GraphRun

    return GraphRun(params_file=s.config, ground_accel=s.record(seconds), case="pca_atmd", clock="realtime",
                    gains=s.gains, bag=s.out / name, metadata_json=s.metadata("pca_atmd", seconds),
                    namespace=None, mode=s.mode, run_dir=s.out / f"{name}.logs", ros2=s.ros2,
                    plant_params={"run_id": name}, **kw)


def _fresh_ns(name: str) -> str:
    return f"/pcatmd_fault_{name}_{uuid.uuid4().hex[:6]}"


def _uncontrolled(controlled: np.ndarray, k0: int, k1: int | None = None) -> int:
    return int(np.count_nonzero(~controlled[max(k0, 0):k1]))


def loop_run(s: Settings, stop: StopSignals, log: Callable[[str], None]) -> list[FaultRow]:
    """One run, the loop faults one after the other, each in a window of its own (samples from its
    injection to the next one's): NaN sample, duplicate + out-of-order sample, a second node set on
    the namespace, controller SIGSTOP 2 s, controller SIGKILL + restart, filter SIGKILL."""
    # Long enough for every fault's longest wait on a loaded machine; what is left after the
    # filter kill is that row's window.
    seconds = 36.0
    run = graph_run(s, "loop", seconds)
    ns = run.namespace
    obs = Observer(ns)
    rows: dict[str, FaultRow] = {}
    marks: dict[str, int] = {}  # fault -> stamp (ns) where its window starts
    try:
        run.start(stop)
        if not obs.spin_until(lambda: obs.last_k >= 200, 90, stop):
            raise RuntimeError(f"loop run did not start (logs in {run.run_dir})")
        la = run.launcher

        # NaN acceleration sample: published right after a real sample, stamped a period ahead
        # of this node's clock (NAN_LEAD_NS), so it reaches the filter as a fresh sample, newer
        # than its last one, even when this process is slow to react: a NaN stamped older than
        # the filter's last sample would be dropped as old, one a period stale dropped as late,
        # and either way would never meet the non-finite check this row is about.
        from pcatmd_control.nodes.imu_cdr import ImuWriter

        writer = ImuWriter("floor3")
        tries: list[dict[str, Any]] = []

        def nan_hook(ns: int, raw: bytes) -> bool:
            if ns != obs.newest_ns:
                return False  # not a real sample (one of the harness's own, heard back)
            ns_ = max(obs.now_ns(), ns) + NAN_LEAD_NS
            obs.sensor.publish(writer.bytes(ns_ // 1_000_000_000, ns_ % 1_000_000_000, math.nan))
            tries[-1].update(t=time.monotonic(), ns=ns_, after_ns=ns)
            return True

        det = None
        for _ in range(NAN_ATTEMPTS):
            tries.append({})
            obs.hooks.append(nan_hook)
            if not obs.spin_until(lambda: "t" in tries[-1], 5, stop):
                raise RuntimeError(f"loop run: no floor sample for the NaN (logs in {run.run_dir})")
            sent = tries[-1]
            marks.setdefault("nan_sample", sent["ns"])  # the window starts at the first try
            if obs.spin_until(lambda t0=sent["t"]: obs.diag_after(t0, "filter_node", 1, "non-finite")
                              is not None, NAN_WAIT_S, stop):
                det = obs.diag_after(sent["t"], "filter_node", 1, "non-finite")
                break
        status = next((m for w, _n, _l, m, _v in obs.diags if det and w == det), None)
        rows["nan_sample"] = FaultRow(
            "nan_sample", "NaN acceleration sample (floor3/acceleration)",
            None if det is None else det - sent["t"],
            "filter_node /diagnostics WARN" if det else "nothing reported", "", None, None, "",
            {"stamp_ns": sent["ns"], "after_stamp_ns": sent["after_ns"], "filter_status": status,
             "attempts": len(tries), "stamps_tried_ns": [x["ns"] for x in tries]})
        obs.spin_for(0.5, stop)

        # A duplicate of sample k and an old sample (k - 5) re-published right after k. The filter
        # answers the duplicate from its cache (retransmissions + 1) when it took sample k; on a
        # loaded machine sample k itself may reach the filter or the controller late and be dropped
        # there (stale_samples_dropped), and its duplicate with it: nothing about duplicates is then
        # shown, so another sample is tried (``attempts``) until the filter re-answered and the
        # controller commanded sample k.
        dup: dict[str, Any] = {}

        def retrans() -> int:
            return int(obs.diag_value("filter_node", "retransmissions") or 0)

        def dup_hook(ns: int, raw: bytes) -> bool:
            # On a real sample k (the newest) with five real ones before it: k again, then k-5.
            if ns != obs.newest_ns or len(obs.recent) < 6:
                return False
            old_ns, old_raw = obs.recent[-6]
            obs.sensor.publish(raw)
            obs.sensor.publish(old_raw)
            dup.update(t=time.monotonic(), ns=ns, old_ns=old_ns)
            return True

        t_seen = None
        dup_tries: list[int] = []
        for _ in range(DUP_ATTEMPTS):
            retrans0 = retrans()
            dup.clear()
            obs.hooks.append(dup_hook)
            if not obs.spin_until(lambda: "t" in dup, 5, stop):
                raise RuntimeError(f"loop run: no floor sample to duplicate (logs in {run.run_dir})")
            marks.setdefault("duplicate_out_of_order", dup["ns"])  # the window starts at the first try
            dup_tries.append(dup["ns"])
            if obs.spin_until(lambda r0=retrans0, k=dup["ns"]: retrans() > r0 and k in obs.commanded,
                              DUP_WAIT_S, stop):
                t_seen = next((w for w, n, _l, _m, v in obs.diags
                               if w >= dup["t"] and n.endswith("/filter_node")
                               and int(v.get("retransmissions", 0) or 0) > retrans0), None)
                break
            obs.spin_for(0.2, stop)
        rows["duplicate_out_of_order"] = FaultRow(
            "duplicate_out_of_order", "duplicated and out-of-order samples (sample k again, then k-5)",
            None if t_seen is None else t_seen - dup["t"],
            "filter_node retransmissions counter (1 Hz /diagnostics); the old sample: not reported"
            if t_seen else "nothing reported", "", None, None, "",
            {"stamp_ns": dup["ns"], "old_stamp_ns": dup["old_ns"], "attempts": len(dup_tries),
             "stamps_tried_ns": dup_tries})

        # A second node set on the same namespace: `pcatmd experiment --namespace <ns>`, started after
        # the sensor faults (starting a Python launcher loads this machine: the windows stay apart).
        obs.spin_for(0.5, stop)
        out2 = s.out / "second_node_set"
        cmd = [sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
               "--duration", "1", "--launch", s.mode, "--namespace", ns, "--out", str(out2)]
        env = dict(os.environ)
        t2 = time.monotonic()
        second = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  start_new_session=True)
        k2 = marks["second_node_set"] = obs.stamps[-1]
        obs.spin_until(lambda: second.poll() is not None, 60, stop)
        if second.poll() is None:
            processes.signal_group(second.pid, signal.SIGKILL)
        _, err = second.communicate()
        t2_end, k2_end = time.monotonic(), obs.stamps[-1]
        lines = [ln for ln in err.splitlines() if "error:" in ln]
        rows["second_node_set"] = FaultRow(
            "second_node_set", "a second node set started on the same namespace (pcatmd experiment)",
            t2_end - t2 if second.returncode == 2 else None,
            "the second launcher's graph check (incl. its start-up)" if second.returncode == 2 else "nothing",
            (f"refused, exit {second.returncode}: {lines[0].split('error: ', 1)[-1]}" if lines
             else f"NOT refused (exit {second.returncode})"), None, None, "",
            {"exit_code": second.returncode, "stderr": err[-500:], "bag_created": out2.exists(),
             "window_stamps_ns": [k2, k2_end]})
        obs.spin_for(0.5, stop)

        # Controller SIGSTOP for 2 s, then SIGCONT.
        t_stop = time.monotonic()
        marks["controller_sigstop"] = obs.stamps[-1]
        la.signal("phase_controller_node", signal.SIGSTOP)
        obs.spin_for(2.0, stop)
        la.signal("phase_controller_node", signal.SIGCONT)
        t_cont = time.monotonic()
        obs.spin_until(lambda: obs.event_after(t_cont, "control_resumed") is not None, RESUME_WAIT_S,
                       stop)
        fb = obs.event_after(t_stop, "fallback_passive")
        resumed = obs.event_after(t_cont, "control_resumed")
        rows["controller_sigstop"] = FaultRow(
            "controller_sigstop", "controller SIGSTOP for 2 s, then SIGCONT",
            None if fb is None else fb - t_stop, "plant_node fallback_passive event" if fb else "nothing",
            "", None, None, "", {"resumed_after_sigcont_s": None if resumed is None else resumed - t_cont})
        obs.spin_for(1.0, stop)

        # Controller SIGKILL, restarted 0.5 s later.
        t_kill = time.monotonic()
        marks["controller_sigkill_restart"] = obs.stamps[-1]
        la.kill("phase_controller_node")
        obs.spin_for(0.5, stop)
        t_restart = time.monotonic()
        new_ctrl = la.start(run.specs["phase_controller_node"])
        node_started: list[float] = []  # when the node process itself started (under `ros2 run`: its child)

        def resumed_seen() -> bool:
            if not node_started:
                age = processes.node_process_age_s(new_ctrl.pid, "phase_controller_node")
                if age is not None:
                    node_started.append(time.monotonic() - age)
            return obs.event_after(t_restart, "control_resumed") is not None

        obs.spin_until(resumed_seen, RESTART_WAIT_S, stop)
        fb = obs.event_after(t_kill, "fallback_passive")
        resumed = obs.event_after(t_restart, "control_resumed")
        rows["controller_sigkill_restart"] = FaultRow(
            "controller_sigkill_restart", "controller SIGKILL, restarted 0.5 s later",
            None if fb is None else fb - t_kill, "plant_node fallback_passive event" if fb else "nothing",
            "", None, None, "", {"restart_to_control_s": None if resumed is None else resumed - t_restart,
                           # the node process's own start: after the `ros2 run` wrapper's start-up
                           "node_start_to_control_s": None if resumed is None or not node_started
                           else resumed - max(node_started[0], t_restart)})
        obs.spin_for(0.5, stop)

        # Filter SIGKILL, not restarted: the rest of the run.
        t_f = time.monotonic()
        marks["filter_sigkill"] = obs.stamps[-1]
        la.kill("filter_node")
        obs.spin_until(lambda: obs.event_after(t_f, "fallback_passive") is not None
                       and obs.diag_after(t_f, "phase_controller_node") is not None, 1.5, stop)
        fb = obs.event_after(t_f, "fallback_passive")
        stale = obs.diag_after(t_f, "phase_controller_node")
        first = min((t for t in (fb, stale) if t is not None), default=None)
        by = ("phase_controller_node /diagnostics (stale input)" if first is not None and first == stale
              else "plant_node fallback_passive event" if first is not None else "nothing")
        rows["filter_sigkill"] = FaultRow(
            "filter_sigkill", "filter SIGKILL (not restarted)", None if first is None else first - t_f, by,
            "", None, None, "", {"fallback_after_s": None if fb is None else fb - t_f,
                           "controller_non_ok_after_s": None if stale is None else stale - t_f})

        run.wait(stop)
        result = run.finish(stop)
        ok = True
    except BaseException:
        ok = False
        raise
    finally:
        obs.close()
        run.close(ok)
    meta, controlled = result["meta"], np.asarray(result["controlled"], bool)
    command = np.asarray(result["command"], float)
    bag = Path(result["bag"])
    cell, facts = bag_status(bag)
    stamps = bag_stamps(bag)
    # Stamps -> the plant's sample indices (the bag holds this run from its sample 0).
    ks = {key: sample_index(stamps, ns) for key, ns in marks.items()}
    order = sorted(ks, key=ks.get)  # type: ignore[arg-type]
    windows = {key: (ks[key], ks[order[i + 1]] if i + 1 < len(order) else None)
               for i, key in enumerate(order)}
    missing = missing_in_windows(obs.stamps, stamps, marks)
    for key, row in rows.items():
        k0, k1 = windows[key]
        row.uncontrolled_samples = _uncontrolled(controlled, k0, k1)
        row.missing_from_bag = missing[key]
        row.bag = cell
        row.details.update(window_samples=[k0, k1], bag=facts)
    w = rows["second_node_set"].details.pop("window_stamps_ns")
    rows["second_node_set"].details["window"] = [sample_index(stamps, w[0]), sample_index(stamps, w[1])]
    # The NaN's k: the first real sample stamped after it (the NaN came between k-1 and k).
    nan_k = rows["nan_sample"].details["k"] = ks["nan_sample"]
    n_try = rows["nan_sample"].details["attempts"]
    rows["nan_sample"].details["filter_counters"] = {
        key: obs.diag_value("filter_node", key)
        for key in ("samples", "rejected_samples", "stale_samples_dropped", "retransmissions")}
    rows["nan_sample"].action = (
        f"filter rejected it (rejected_samples {obs.diag_value('filter_node', 'rejected_samples')}"
        + (f"; {n_try} NaNs sent, the first {n_try - 1} dropped before its check" if n_try > 1
           else "") + "); "
        f"commands stayed finite ({int(np.count_nonzero(~np.isfinite(command[controlled])))} non-finite)")
    rows["nan_sample"].details["command_at_k"] = float(command[nan_k]) if nan_k < command.size else None
    from pcatmd_control.config.specimen import load_specimen

    check = filter_against_offline(bag, load_specimen(s.config).filter.sos)
    rows["nan_sample"].details["filter_vs_offline"] = check
    rows["duplicate_out_of_order"].details["filter_vs_offline"] = check
    d_det = rows["duplicate_out_of_order"].details
    d_det["k"] = sample_index(stamps, d_det["stamp_ns"])
    d_det["old_k"] = sample_index(stamps, d_det["old_stamp_ns"])
    per_stamp = _messages_per_stamp(bag, d_det["stamp_ns"], d_det["old_stamp_ns"])
    rows["duplicate_out_of_order"].details.update(per_stamp)
    answered = {2: "answered the duplicate from its cache",
                1: "dropped the duplicate (the next sample was already in)"}.get(
        per_stamp["filtered_at_k"], "never took sample k (it came late) nor its duplicate")
    if d_det["attempts"] > 1:
        answered += f" (sample {d_det['attempts']} tried; the earlier ones reached it late)"
    rows["duplicate_out_of_order"].action = (
        f"filter {answered} ({per_stamp['filtered_at_k']} filtered messages for stamp k) and dropped "
        f"the old one ({per_stamp['filtered_at_k_minus_5']} for k-5); filter output = offline filter "
        f"over the {check['compared']} samples (max diff {check['max_abs_diff']:.1e}); "
        f"controller: {per_stamp['commands_at_k']} command(s) for stamp k")
    s_det = rows["controller_sigstop"].details
    rows["controller_sigstop"].action = (
        "passive TMD (u = 0) while stopped; control resumed "
        + (f"{s_det['resumed_after_sigcont_s']:.2f} s after SIGCONT" if s_det["resumed_after_sigcont_s"]
           is not None else f"NOT within {RESUME_WAIT_S:g} s of SIGCONT"))
    r_det = rows["controller_sigkill_restart"].details
    own = r_det.get("node_start_to_control_s")
    rows["controller_sigkill_restart"].action = (
        "passive TMD (u = 0); the new controller took control "
        + (f"{r_det['restart_to_control_s']:.2f} s after it was started"
           + (f" ({own:.2f} s after its node process started)" if own is not None else "")
           if r_det["restart_to_control_s"] is not None else f"NOT within {RESTART_WAIT_S:g} s of its start"))
    k_f = ks["filter_sigkill"]
    rows["filter_sigkill"].action = (f"passive TMD (u = 0) for the rest of the run "
                                     f"({(controlled.size - k_f) * DT:.1f} s)")
    for row in rows.values():
        row.details["plant"] = {k: meta.get(k) for k in ("deadline_misses", "passive_fallback_samples",
                                                         "fallback_events", "samples")}
    log(f"loop run: {meta.get('samples')} samples, {meta.get('fallback_events')} fallbacks")
    return [rows[k] for k in ROWS if k in rows]


def _messages_per_stamp(bag: Path, want: int, old: int) -> dict[str, Any]:
    """Filtered messages and commands in the bag with the stamp ``want`` (ns) of the duplicated
    sample k (and ``old``, that of sample k-5), and whether the filtered values with the
    duplicate stamp are the same answer."""
    from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, load_bag

    b = load_bag(bag)
    out: dict[str, Any] = {}
    for name, topic in b.topics.items():
        if name.endswith("/floor3/acceleration/filtered"):
            imu = decode_imu(topic)
            st, y = imu["stamp_ns"], imu["linear_acceleration"][:, 0]
            out["filtered_at_k"] = int(np.count_nonzero(st == want))
            out["filtered_at_k_minus_5"] = int(np.count_nonzero(st == old))
            out["duplicate_answers_equal"] = bool(np.unique(y[st == want]).size <= 1)
        elif name.endswith("/atmd/force_command"):
            st = decode_joint_state(topic)["stamp_ns"]
            out["commands_at_k"] = int(np.count_nonzero(st == want))
    return out


def filter_against_offline(bag: Path, sos: np.ndarray) -> dict[str, Any]:
    """The filter node's outputs in the bag against :class:`IirFilter` run offline over the finite
    samples of the bag's floor acceleration it answered, once each in stamp order: equal if the
    registers advanced exactly once per answered sample and no NaN, duplicate or old sample
    entered them.

    In real time the filter legitimately leaves some samples unanswered, registers untouched: one
    older than a period when it arrives (issue 8, point 5), one that comes while its output has no
    reader yet, and every sample after it is killed. The samples it advanced on are exactly those
    with an output of their stamp (it publishes each step, and answers a repeated stamp from its
    cache), so the offline filter runs over those (``unanswered`` counts the others). A NaN that
    entered the registers would make every later output NaN (``max_abs_diff`` NaN) and leave an
    output without a finite input; a duplicate or old sample that advanced them would shift every
    later output."""
    from pcatmd_control.filter.iir_filter import IirFilter

    from pcatmd_sim.bags.reader import decode_imu, load_bag

    b = load_bag(bag)
    src = next(t for n, t in b.topics.items() if n.endswith("/floor3/acceleration"))
    out = next(t for n, t in b.topics.items() if n.endswith("/floor3/acceleration/filtered"))
    x_imu, y_imu = decode_imu(src), decode_imu(out)
    x_st, x = x_imu["stamp_ns"], x_imu["linear_acceleration"][:, 0]
    keep = np.isfinite(x)
    x_st, x = x_st[keep], x[keep]
    x_st, first = np.unique(x_st, return_index=True)
    x = x[first]
    y_st, y_first = np.unique(y_imu["stamp_ns"], return_index=True)
    y = y_imu["linear_acceleration"][y_first, 0]  # the first answer of each stamp
    answered = np.isin(x_st, y_st)
    f = IirFilter(sos)
    ref = np.array([f.step(float(v)) for v in x[answered]])
    xa_st = x_st[answered]
    idx = np.searchsorted(xa_st, y_st)
    ok = (idx < xa_st.size) & (xa_st[np.minimum(idx, xa_st.size - 1)] == y_st)
    diff = np.abs(y[ok] - ref[idx[ok]])
    # np.max, not nanmax: a NaN output is a failure, not a sample to skip.
    return {"compared": int(ok.sum()), "max_abs_diff": float(np.max(diff)) if diff.size else None,
            "outputs_without_input": int((~ok).sum()), "unanswered": int((~answered).sum())}


def node_kill_run(s: Settings, exe: str, stop: StopSignals, log: Callable[[str], None]) -> FaultRow:
    """SIGKILL the plant or the recorder 1.5 s into a 5 s run."""
    from pcatmd_sim.experiment.errors import LaunchError

    seconds = 5.0
    name = "plant_sigkill" if exe == "plant_node" else "recorder_sigkill"
    run = graph_run(s, name, seconds)
    obs = Observer(run.namespace)
    ok = False
    try:
        run.start(stop)
        if not obs.spin_until(lambda: obs.last_k >= 300, 90, stop):
            raise RuntimeError(f"{name} run did not start (logs in {run.run_dir})")
        t_kill = time.monotonic()
        if exe == "plant_node":
            seen_at_kill = len(obs.stamps)
            processes.signal_group(run.launcher.procs["plant_node"].pid, signal.SIGKILL)
            try:
                run.wait(stop)
                error = ""
            except LaunchError as err:
                error = str(err)
            t_seen = time.monotonic()
            obs.spin_until(lambda: obs.diag_after(t_kill, "phase_controller_node") is not None
                           and obs.diag_after(t_kill, "filter_node") is not None, 1.0, stop)
            stale = [t for t in (obs.diag_after(t_kill, "phase_controller_node"),
                                 obs.diag_after(t_kill, "filter_node")) if t is not None]
            t0 = time.monotonic()
            codes = run.launcher.stop_all()
            t_stopped = time.monotonic() - t0
            cell, facts = bag_status(Path(run.bag))
            stamps = readable_stamps(Path(run.bag))
            played, played_before = played_count(obs, stamps), played_count(obs, stamps, seen_at_kill)
            first = min([t_seen, *stale])
            by = ("node /diagnostics (stale input)" if stale and first == min(stale)
                  else "launcher (the plant's process ended)")
            row = FaultRow("plant_sigkill", "plant SIGKILL", first - t_kill, by,
                           f"launcher: '{error.split(':')[0]}: killed by SIGKILL', stopped the other "
                           f"{len(codes) - 1} nodes in {t_stopped:.2f} s, bag closed",
                           None, lost_from_bag(obs, stamps), cell,
                           {"played": played, "played_at_kill": played_before, "launcher_error": error,
                            "stale_reports_after_s": [t - t_kill for t in stale], "exit_codes": codes,
                            "bag": facts})
        else:
            seen_at_kill = len(obs.stamps)
            processes.signal_group(run.launcher.procs["bag_recorder_node"].pid, signal.SIGKILL)
            obs.spin_until(lambda: "bag_recorder_node" in run.watch_children(), 2.0, stop)
            seen = run.deaths.get("bag_recorder_node", (None, None))[0]
            run.wait(stop)
            result = run.finish(stop, check_recorder=False)
            played = int(result["meta"]["samples"])
            cell, facts = bag_status(Path(run.bag))
            in_bag = facts.get("samples_in_bag", 0)
            at_kill = played_count(obs, readable_stamps(Path(run.bag)), seen_at_kill)
            unc = _uncontrolled(np.asarray(result["controlled"], bool), 0)
            row = FaultRow("recorder_sigkill", "recorder SIGKILL", None if seen is None else seen - t_kill,
                           "launcher (the recorder's process ended)" if seen else "nothing",
                           f"run went on to the end ({unc} samples without control); the bag keeps "
                           f"{in_bag} samples, up to its last flush ({max(0, at_kill - in_bag)} samples "
                           f"before the kill were not yet flushed)",
                           unc, max(0, played - in_bag), cell,
                           {"played": played, "played_at_kill": at_kill, "uncontrolled": unc,
                            "fallback_events": int(result["meta"].get("fallback_events", 0)), "bag": facts})
        ok = True
    finally:
        obs.close()
        run.close(ok)
    log(f"{name}: done")
    return row


CHILD = "--child"


def launcher_kill_run(s: Settings, sig: signal.Signals, stop: StopSignals, log: Callable[[str], None]
                      ) -> FaultRow:
    """A launcher process (``run_one``, as ``pcatmd experiment`` calls it) gets ``sig`` 1.5 s into
    its run; measured: how long until no process of the run is left, and the bag."""
    name = f"launcher_{sig.name.lower()}"
    ns = _fresh_ns(name)
    bag = s.out / name
    outer = os.environ.get(processes.RUN_MARKER_ENV, "")
    marker = f"{outer}/faults-{uuid.uuid4().hex[:10]}" if outer else f"faults-{uuid.uuid4().hex[:10]}"
    spec = {"record": "el_centro", "pga_gal": 65.0, "case": "pca_atmd", "clock": "realtime",
            "duration_s": 30.0, "bag": str(bag), "launch": s.mode, "namespace": ns, "config": s.config,
            "ros2": s.ros2, "noise_seed": 0,
            "gains": list(s.gains) if s.gains is not None else None}
    env = dict(os.environ)
    env[processes.RUN_MARKER_ENV] = marker
    obs = Observer(ns)
    proc = subprocess.Popen([sys.executable, "-m", "pcatmd_sim.experiment.faults", CHILD, json.dumps(spec)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        if not obs.spin_until(lambda: obs.last_k >= 300 or proc.poll() is not None, 90, stop):
            raise RuntimeError(f"{name}: the launcher's run did not start")
        n_procs = len(processes.marked_processes(marker))
        t_sig = time.monotonic()
        os.kill(proc.pid, sig)
        end = t_sig + 30
        while time.monotonic() < end and processes.marked_processes(marker):
            obs.spin_for(0.05, stop)
        gone = time.monotonic()
        left = processes.marked_processes(marker)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            err = ""
    finally:
        obs.close()
        if proc.poll() is None:
            processes.signal_group(proc.pid, signal.SIGKILL)
            proc.wait()
    for pid in left:  # the table reports them; the harness must not leave them behind
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)
    cell, facts = bag_status(bag)
    stamps = readable_stamps(bag)
    played = played_count(obs, stamps)
    how = ("flag handler -> every node group SIGINT" if sig == signal.SIGTERM
           else "kernel parent-death signal (SIGTERM) to every node")
    action = (f"{n_procs} processes of the run all ended in {gone - t_sig:.2f} s ({how}); "
              f"launcher exit {proc.returncode}" if not left
              else f"{len(left)} of {n_procs} processes LEFT RUNNING: {processes.describe(left)}")
    log(f"{name}: done")
    return FaultRow(name, f"launcher {sig.name}", gone - t_sig if not left else None,
                    "every process of the run gone (run marker)" if not left else "processes left",
                    action, None, lost_from_bag(obs, stamps), cell,
                    {"processes": n_procs, "left": left, "launcher_exit": proc.returncode,
                     "launcher_stderr": err[-300:], "played": played, "bag": facts})


def atmd_kill_run(s: Settings, stop: StopSignals, log: Callable[[str], None]) -> FaultRow:
    """One ATMD's phase controller SIGKILLed on the 3-ATMD tall building (``experiment
    --kill-controller``, a process per node, recorder on, lock-step, no noise): detected by the
    plant's ``fallback_passive`` event for that ATMD (its wall time minus the kill's; the plant's
    ``command_timeout_s`` is 1 s for these runs), that ATMD passive to the end while the others
    keep controlling, and what it cost: the roof's and the worst floor's RL1 of the run against
    the offline run with every controller (uncontrolled reference offline too: lock-step ROS runs
    equal the offline simulator, tests/ros/test_multi_nodes.py)."""
    import datetime as _dt

    from pcatmd_control.config.specimen import default_config_path, load_specimen

    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.experiment.single_run import run_one
    from pcatmd_sim.plant.metrics import building_weight
    from pcatmd_sim.plant.offline import simulate_atmds
    from pcatmd_sim.plant.run_inputs import load_input, resolve_gains
    from pcatmd_sim.plant.table5 import per_floor_record_metrics

    stop.check("fault table")
    config = Path(default_config_path()).parent / MULTI_CONFIG
    ms = load_specimen(config)
    gains, _ = resolve_gains(ms, None)  # designed: what `experiment --config` runs
    gm = load_input(ms, "el_centro", 65.0)
    n = round(MULTI_SECONDS / ms.dt)
    bag = s.out / "atmd_controller_sigkill" / "pca_atmd"
    bag.parent.mkdir(parents=True, exist_ok=True)
    res = run_one({"ground_motion": gm, "case": "pca_atmd", "gains": list(gains), "config": str(config),
                   "launch": s.mode, "duration_s": MULTI_SECONDS, "noise_seed": None, "bag": str(bag),
                   "kill_controller": (MULTI_VICTIM, MULTI_KILL_S), "namespace": _fresh_ns("atmd_kill"),
                   "ros2": s.ros2, "run_dir": str(s.out / "atmd_controller_sigkill" / "logs")})
    meta = res["meta"]
    i = ms.names.index(MULTI_VICTIM)
    atmds = meta["atmds"]
    passive = int(atmds[i]["passive_fallback_samples"])
    others = [a for j, a in enumerate(atmds) if j != i]
    events = load_run(bag).events
    fb = next((e for e in events if e.get("event") == "fallback_passive"
               and (e.get("details") or {}).get("atmd") == MULTI_VICTIM), None)
    detected = None
    if fb is not None and res.get("killed_at_unix_s") is not None:
        at = _dt.datetime.fromisoformat(str(fb["time"]).replace("Z", "+00:00")).timestamp()
        detected = max(0.0, at - float(res["killed_at_unix_s"]))  # event times are to the ms
    xg = gm.accel[:n]
    unc = simulate_atmds(ms, xg, "uncontrolled")
    full = simulate_atmds(ms, xg, "pca_atmd", gains)
    w = building_weight(ms)
    got = per_floor_record_metrics({"uncontrolled": unc, "pca_atmd": res["response"]}, w, ms.names,
                               ms.system.atmds)["pca_atmd"]
    ref = per_floor_record_metrics({"uncontrolled": unc, "pca_atmd": full}, w, ms.names,
                               ms.system.atmds)["pca_atmd"]
    keep = "; ".join(f"{a['name']} {a['passive_fallback_samples']}" for a in others)
    rms = {a["name"]: a["rms_force_N"] / 1e3 for a in got["atmds"]}
    rms_full = {a["name"]: a["rms_force_N"] / 1e3 for a in ref["atmds"]}
    cell, facts = bag_status(bag)
    action = (f"{MULTI_VICTIM} passive TMD (u = 0) for the rest of the run ({passive * ms.dt:.1f} s); the "
              f"others kept controlling (samples without a command: {keep}); cost against every "
              f"controller (offline): roof RL1 {got['RL1_pct']:.1f} % vs {ref['RL1_pct']:.1f} %, worst-floor "
              f"RL1 {got['worst_floor']['RL1_pct']:.1f} % vs {ref['worst_floor']['RL1_pct']:.1f} %, "
              f"{MULTI_VICTIM} RMS force {rms[MULTI_VICTIM]:.2f} vs {rms_full[MULTI_VICTIM]:.2f} kN")
    row = FaultRow("atmd_controller_sigkill",
                   f"one ATMD's controller SIGKILL ({MULTI_VICTIM} of {ms.n_atmds}, {MULTI_CONFIG}, "
                   f"lock-step, {MULTI_KILL_S:g} s into a {MULTI_SECONDS:g} s run)",
                   detected, f"plant_node fallback_passive event ({MULTI_VICTIM} only)" if fb else "nothing",
                   action, passive,
                   None if facts.get("samples_in_bag") is None
                   else max(0, int(meta["samples"]) - int(facts["samples_in_bag"])), cell,
                   {"controller_killed": meta["controller_killed"], "samples": int(meta["samples"]),
                    "atmds": atmds, "gains": [{"name": nm, "Ga": g.Ga, "ga": g.ga}
                                              for nm, g in zip(ms.names, gains, strict=True)],
                    "killed": {"roof_RL1_pct": got["RL1_pct"], "roof_RL2_pct": got["RL2_pct"],
                               "worst_floor": got["worst_floor"], "rms_force_kN": rms},
                    "every_controller_offline": {"roof_RL1_pct": ref["RL1_pct"],
                                                 "roof_RL2_pct": ref["RL2_pct"],
                                                 "worst_floor": ref["worst_floor"], "rms_force_kN": rms_full},
                    "bag": facts})
    log("atmd_controller_sigkill: done")
    return row


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False


def check_one_atmd_config(config: str | Path | None) -> str:
    """The config path the fault runs use (default: the repo's paper specimen), checked before any
    run: it reads as a specimen, and with one ATMD -- the fault runs start one node set without
    ``atmd:=<name>``, so a list-form config (``specimen.atmds``) waited 90 s for a loop that never
    started and ended in a traceback. Raises PcatmdError (one line)."""
    from pcatmd_control.config.specimen import (
        default_config_path,
        is_list_form,
        load_specimen,
        read_parameter_file,
    )
    from pcatmd_control.errors import PcatmdError

    path = str(config or default_config_path())
    if is_list_form(read_parameter_file(path)):
        raise PcatmdError(f"--config: {path} lists its ATMDs (specimen.atmds); the fault runs take a "
                          "one-ATMD config (specimen.atmd, e.g. config/paper_specimen.yaml)")
    load_specimen(path)
    return path


def run_fault_table(out: str | Path, *, config: str | Path | None = None, mode: str = "installed",
                    ros2: str | bool | None = None, gains: tuple[float, float] | None = None,
                    only: list[str] | None = None, log: Callable[[str], None] | None = None
                    ) -> list[FaultRow]:
    """Every row of the fault table (or the runs holding ``only`` rows), measured under ``out``."""
    from pcatmd_control.errors import PcatmdError

    bad = sorted(set(only or []) - set(ROWS))
    if bad:
        raise PcatmdError(f"--only: unknown fault {', '.join(bad)} (one of {', '.join(ROWS)})")
    config = check_one_atmd_config(config)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise PcatmdError(f"--out: {out} exists and is not empty")
    out.mkdir(parents=True, exist_ok=True)
    s = Settings(config, out, mode, ros2, gains)
    log = log or (lambda _m: None)
    want = set(only or ROWS)
    rows: list[FaultRow] = []
    loop_keys = {"controller_sigkill_restart", "controller_sigstop", "filter_sigkill", "nan_sample",
                 "duplicate_out_of_order", "second_node_set"}
    with StopSignals() as stop:
        if want & loop_keys:
            rows += [r for r in loop_run(s, stop, log) if r.key in want]
        if "plant_sigkill" in want:
            rows.append(node_kill_run(s, "plant_node", stop, log))
        if "recorder_sigkill" in want:
            rows.append(node_kill_run(s, "bag_recorder_node", stop, log))
        if "launcher_sigterm" in want:
            rows.append(launcher_kill_run(s, signal.SIGTERM, stop, log))
        if "launcher_sigkill" in want:
            rows.append(launcher_kill_run(s, signal.SIGKILL, stop, log))
        if "atmd_controller_sigkill" in want:
            rows.append(atmd_kill_run(s, stop, log))
        if want & set(INTERLOCK_ROWS):
            from pcatmd_sim.experiment.interlock_faults import interlock_rows

            rows += interlock_rows(s, want, log)
    return sorted(rows, key=lambda r: ROWS.index(r.key))


#: The two sample counts' column heads: what each counts (a cell of ``—``: not counted for the row).
UNCONTROLLED_HEAD = "samples without a command"
MISSING_HEAD = "samples missing from the bag"


def format_table(rows: list[FaultRow]) -> str:
    """Markdown table: fault | time to detect | detected by | what the system did | samples
    without a command | samples missing from the bag | bag readable."""
    head = (f"| fault | time to detect | detected by | what the system did | {UNCONTROLLED_HEAD} | "
            f"{MISSING_HEAD} | bag readable |\n|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        det = ("not detected" if r.detected_s is None
               else f"{r.detected_s * 1e3:.1f} ms" if r.detected_s < 0.1 else f"{r.detected_s:.2f} s")
        unc = "—" if r.uncontrolled_samples is None else str(r.uncontrolled_samples)
        gone = "—" if r.missing_from_bag is None else str(r.missing_from_bag)
        # A '|' inside a cell (|stroke| in an interlock's reason) would split it: escaped.
        cells = [str(c).replace("|", "\\|")
                 for c in (r.fault, det, r.detected_by, r.action, unc, gone, r.bag)]
        lines.append(f"| {' | '.join(cells)} |")
    return "\n".join(lines)


def _child(spec_json: str) -> int:
    """The launcher process of the launcher rows: one ``run_one``."""
    from pcatmd_sim.experiment.single_run import run_one

    spec = json.loads(spec_json)
    try:
        run_one(spec)
    except KeyboardInterrupt as err:
        from pcatmd_sim.experiment.stop_signals import exit_code

        print(f"interrupted: {err}", file=sys.stderr, flush=True)
        return exit_code(err)
    return 0


if __name__ == "__main__" and len(sys.argv) == 3 and sys.argv[1] == CHILD:
    sys.exit(_child(sys.argv[2]))
