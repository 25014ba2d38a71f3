"""The fault harness: the rows (:class:`FaultRow`), what the harness watches on the graph
(:class:`Observer`, on the one graph probe), the bag checks every row makes, and the runs' settings
(:class:`Settings`). The faults themselves are in :mod:`.loop` (one function per fault of the
loop run) and :mod:`.kills`; :mod:`.table` runs them all."""

from __future__ import annotations

import math
import struct
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
#: Samples the loop run keeps for its last fault (filter SIGKILL, the rest of the run): the wait
#: for a restarted controller to take control ends at the latest when only these are left to
#: play. A restart is `ros2 run`, Python start-up and imports: about a second on a quiet 2-core
#: machine, 9 s beside 4 busy loops; the wait is counted in the run's samples, not in seconds.
FILTER_ROW_SAMPLES = 1000
#: How long a fault that stops control waits at most for the plant to be controlled before it is
#: injected (s): a bound on a hang. On a loaded machine the plant falls back to the passive TMD
#: by itself now and then (commands that come a period late are dropped) and resumes when they
#: are back; a fault injected while it is already passive would show no fallback of its own.
CONTROL_WAIT_S = 20.0
#: How long the filter SIGKILL waits at most for both of its signs (the plant's fallback event
#: and the controller's stale-input status, 1 Hz) (s): a bound on a hang, not an expected time.
FILTER_DETECT_WAIT_S = 10.0
#: How long the loop run waits at most for control to come back after SIGCONT (s): a bound on a
#: hang, not an expected time (real-time readers keep the newest 2 samples, so control comes back
#: within a few periods on an idle machine); the run goes on as soon as the plant's
#: control_resumed event is seen.
RESUME_WAIT_S = 15.0
#: Row keys in table order.
ROWS = ("controller_sigkill_restart", "controller_sigstop", "filter_sigkill", "plant_sigkill",
        "recorder_sigkill", "launcher_sigterm", "launcher_sigkill", "nan_sample",
        "duplicate_out_of_order", "second_node_set", "atmd_controller_sigkill",
        *INTERLOCK_ROWS)
#: The decentralisation row: this bundled config's ATMD ``MULTI_VICTIM`` loses its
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
    """What the fault harness watches, on the one graph probe
    (:class:`pcatmd_sim.experiment.probe.GraphProbe`): the run's events and every
    ``/diagnostics`` status (with their arrival time, ``time.monotonic()``), the stamps of the
    samples the plant plays and of the controller's commands, and the floor acceleration topic,
    on which it can publish (a faulty sensor).

    Samples are named by their stamps (ns): ``stamps`` holds the ``structure/response`` stamps
    seen, one per sample played; ``recent`` the newest real (finite, newer than any before) floor
    acceleration messages, for the hooks that re-publish them. Every other attribute is the
    probe's (spinning, events, diagnostics).
    """

    def __init__(self, namespace: str, floor: int = 3) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu, JointState

        from pcatmd_sim.experiment.probe import GraphProbe

        self.namespace = namespace
        self.probe = GraphProbe("fault_observer")
        self.probe.record_events(namespace)
        self.probe.record_diagnostics()
        self.stamps = self.probe.track_stamps(f"{namespace}/structure/response", JointState)
        # The controller's commands, by stamp: best effort matches any writer's reliability.
        self.commanded = self.probe.track_stamps(
            f"{namespace}/atmd/force_command", JointState,
            QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                       depth=1000), newer_only=False)
        # The filter's answers, by stamp: a sample the filter took once shows up here.
        self.filtered = self.probe.track_stamps(
            f"{namespace}/floor{floor}/acceleration/filtered", Imu,
            QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                       depth=1000), newer_only=False)
        self.recent: deque[tuple[int, bytes]] = deque(maxlen=100)
        self.hooks: list[Callable[[int, bytes], bool]] = []
        topic = f"{namespace}/floor{floor}/acceleration"
        self.probe.on_raw(topic, Imu, self._on_sample)
        from pcatmd_control.nodes.qos import data_qos

        self.sensor = self.probe.node.create_publisher(Imu, topic, data_qos())

    def __getattr__(self, name: str) -> Any:
        return getattr(self.probe, name)

    @property
    def last_k(self) -> int:
        """Index of the newest sample seen, counted from the first one seen (the plant's k when
        the observer saw the run from its sample 0)."""
        return len(self.stamps) - 1

    @property
    def newest_ns(self) -> int:
        """Stamp (ns) of the newest real floor acceleration sample seen (-1: none yet)."""
        return self.recent[-1][0] if self.recent else -1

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

    def plant_controlled(self) -> bool:
        """Whether the plant applies the controller's commands, as its own events have it: its
        latest ``fallback_passive`` / ``control_resumed`` event is not a fallback (none yet: it
        starts controlled)."""
        modes = [e.get("event") for _w, e in self.probe.events
                 if e.get("event") in ("fallback_passive", "control_resumed")]
        return not modes or modes[-1] == "control_resumed"

    def wait_for_control(self, stop: StopSignals | None = None) -> float | None:
        """Spin until :meth:`plant_controlled` (at most :data:`CONTROL_WAIT_S`): the seconds it
        took, None if the plant stayed passive. Callbacks run only while this observer spins, so
        any fallback after the return arrives after the caller's next ``time.monotonic()``."""
        t0 = time.monotonic()
        if not self.spin_until(self.plant_controlled, CONTROL_WAIT_S, stop):
            return None
        return time.monotonic() - t0

    def spin_until(self, done: Callable[[], bool], timeout_s: float, stop: StopSignals | None = None) -> bool:
        return self.probe.spin_until(done, timeout_s, stop, what="fault table")

    def spin_for(self, seconds: float, stop: StopSignals | None = None) -> None:
        self.spin_until(lambda: False, seconds, stop)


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


def fresh_namespace(name: str) -> str:
    return f"/pcatmd_fault_{name}_{uuid.uuid4().hex[:6]}"


def uncontrolled_count(controlled: np.ndarray, k0: int, k1: int | None = None) -> int:
    return int(np.count_nonzero(~controlled[max(k0, 0):k1]))


def control_counts(controlled: np.ndarray, k0: int = 0, k1: int | None = None) -> dict[str, int]:
    """Counts of samples ``k0 .. k1`` (the plant's per-sample "a command was applied"): how many
    were controlled, the longest stretch of consecutive ones without a command, and how many
    were controlled after the first sample without one (> 0: control came back). Counts a
    loaded machine moves only by what it loses itself (a late command here and there), unlike a
    fault that stops control: that is one long stretch, and nothing controlled after it."""
    c = np.asarray(controlled, bool)[max(k0, 0):k1]
    off = np.flatnonzero(~c)
    longest = 0
    if off.size:
        breaks = np.flatnonzero(np.diff(off) != 1)
        starts = np.r_[0, breaks + 1]
        ends = np.r_[breaks, off.size - 1]
        longest = int((ends - starts + 1).max())
    return {"controlled": int(np.count_nonzero(c)), "longest_uncontrolled_stretch": longest,
            "controlled_after_first_uncontrolled": int(np.count_nonzero(c[off[0]:])) if off.size else 0}
