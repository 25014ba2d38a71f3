"""The real bag_recorder_node as a subprocess: messages from an rclpy publisher end up in a bag that
rosbags AnyReader reads back (counts, types, stamps); the run metadata published transient-local
(as the plant does) before the recorder started is stored; SIGINT and SIGTERM close it cleanly;
after SIGKILL the bag is readable up to its last flush and the analysis says from when data may be
missing.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from helpers.bags import durable_messages
from helpers.paths import REPO
from helpers.wait import wait_until
from pcatmd_control.nodes.qos import METADATA_QOS
from pcatmd_sim.bags.analysis import analyze_paths, load_run
from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, load_bag
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from pcatmd_msgs_json import decode, encode, event, run_metadata

SRC = os.pathsep.join(str(REPO / p) for p in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim"))
DT = 0.005
N = 300
QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=2000)


def _metadata(case: str = "pca_atmd", run_id: str = "rec-test") -> dict:
    return run_metadata(run_id=run_id, specimen_name="paper", specimen_parameters={}, record_key="el_centro",
                        substitute_for=None, provenance=None, pga_gal=65.0, case=case,
                        gains={"Ga": 420.7233, "ga": 0.9026} if case != "uncontrolled" else None,
                        filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=DT)


@pytest.fixture(scope="module")
def ros():
    rclpy.init()
    node = rclpy.create_node(f"recorder_test_{uuid.uuid4().hex[:8]}")
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


class Rig:
    """A recorder subprocess on a unique namespace plus the test's publishers (the plant's part:
    the run metadata, transient-local, is published before the recorder starts)."""

    RELATIVE = ("ground/acceleration", "structure/response", "experiment/events", "experiment/run_metadata")

    def __init__(self, node, tmp_path: Path, flush_s: float = 0.2, storage: str = "mcap",
                 executor: str = "single", extra: dict | None = None) -> None:
        self.node = node
        self.ns = f"/pcatmd_test_{uuid.uuid4().hex[:10]}"
        self.out = tmp_path / "bag"
        self.topics = [f"{self.ns}/{t}" for t in self.RELATIVE]
        self.metadata = node.create_publisher(String, self.topics[3], METADATA_QOS)
        self.metadata.publish(String(data=encode(_metadata())))
        params = tmp_path / "recorder.yaml"
        # Relative topic names: resolved in the recorder's namespace (-r __ns:=).
        params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
            "output": str(self.out), "topics": list(self.RELATIVE), "storage_id": storage,
            "flush_interval_s": flush_s, "executor": executor, **(extra or {})}}}))
        env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pcatmd_sim.nodes.bag_recorder_node", "--ros-args",
             "--params-file", str(params), "-r", f"__ns:={self.ns}"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.imu = node.create_publisher(Imu, self.topics[0], QOS)
        self.resp = node.create_publisher(JointState, self.topics[1], QOS)
        self.events = node.create_publisher(String, self.topics[2], QOS)
        self.received = -1
        self.foreign_dropped = -1
        self.diag = node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        wait_until(lambda: all(p.get_subscription_count() >= 1 for p in (self.imu, self.resp, self.events)),
                   30, "the recorder subscribed", alive=(self.proc,),
                   tick=lambda: rclpy.spin_once(node, timeout_sec=0.05))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if values.get("output") == str(self.out):
                self.received = int(values.get("received", -1))
                self.foreign_dropped = int(values.get("other_namespace_statuses_dropped", -1))

    def publish(self, k0: int, k1: int) -> None:
        for k in range(k0, k1):
            ns = round(k * DT * 1e9)
            imu = Imu()
            imu.header.stamp.sec, imu.header.stamp.nanosec = ns // 10**9, ns % 10**9
            imu.linear_acceleration.x = float(np.sin(0.05 * k))
            self.imu.publish(imu)
            js = JointState()
            js.header.stamp = imu.header.stamp
            js.name = ["floor1", "floor2", "floor3", "atmd3"]
            a = float(np.sin(0.05 * k))
            js.position = [0.001 * a, 0.002 * a, 0.003 * a, 0.003 * a + 0.01 * np.cos(0.05 * k)]
            js.velocity = [0.0, 0.0, 0.0, 0.0]
            js.effort = [a, 2 * a, 3 * a, 0.0]
            self.resp.publish(js)

    def wait_received(self, count: int, timeout: float = 30.0) -> None:
        wait_until(lambda: self.received >= count, timeout, f"the recorder's count of {count} messages",
                   tick=lambda: rclpy.spin_once(self.node, timeout_sec=0.05))

    def stop(self, sig: int, timeout: float = 30.0) -> tuple[int, str]:
        self.proc.send_signal(sig)
        try:
            _, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise
        finally:
            for ent in (self.imu, self.resp, self.events, self.metadata):
                self.node.destroy_publisher(ent)
            self.node.destroy_subscription(self.diag)
        return self.proc.returncode, err


@pytest.mark.parametrize(("sig", "storage", "executor"), [
    (signal.SIGINT, "mcap", "single"), (signal.SIGTERM, "sqlite3", "single"),
    (signal.SIGTERM, "mcap", "events"), (signal.SIGINT, "sqlite3", "events")])
def test_recorded_bag_reads_back_with_counts_types_and_stamps(ros, tmp_path, sig, storage, executor):
    rig = Rig(ros, tmp_path, storage=storage, executor=executor)
    t_before = time.time_ns()
    rig.publish(0, N)
    done = String()
    done.data = event("run_finished", "rec-test", sim_time_s=(N - 1) * DT)
    rig.events.publish(done)
    rig.wait_received(2 * N + 2)  # + the run metadata and the run_finished event
    t_after = time.time_ns()
    rc, err = rig.stop(sig)
    assert rc == 0, err
    assert "no loss" in err
    assert (rig.out / "metadata.yaml").is_file()  # closed cleanly
    ts = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([rig.out], default_typestore=ts) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns[rig.topics[0]].msgtype == "sensor_msgs/msg/Imu"
        assert conns[rig.topics[1]].msgtype == "sensor_msgs/msg/JointState"
        assert conns[rig.topics[0]].msgcount == N and conns[rig.topics[1]].msgcount == N
        stamps, times, events, metadata = [], [], [], []
        for conn, t_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == rig.topics[1]:
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                times.append(t_ns)
            elif conn.topic == rig.topics[2]:
                events.append(decode(msg.data))
            elif conn.topic == rig.topics[3]:
                metadata.append(decode(msg.data, "run_metadata"))
    np.testing.assert_array_equal(stamps, [round(k * DT * 1e9) for k in range(N)])
    # Bag time = the recorder's node clock (no use_sim_time here: the system clock).
    assert t_before <= times[0] and times[-1] <= t_after and np.all(np.diff(times) >= 0)
    kinds = [e["event"] for e in events]
    assert kinds == ["run_finished", "recorder_stopped"]
    assert [m["run_id"] for m in metadata] == ["rec-test"]  # published before the recorder started
    assert events[-1]["details"]["counts"][rig.topics[1]] == {"received": N, "written": N}
    bag = load_bag(rig.out)
    assert bag.complete and decode(bag.custom_data["pcatmd.run_metadata"])["run_id"] == "rec-test"
    imu = decode_imu(bag.topics[rig.topics[0]])
    np.testing.assert_array_equal(imu["linear_acceleration"][:, 0], np.sin(0.05 * np.arange(N)))


@pytest.mark.parametrize("depth", [0, 1000])
def test_a_lockstep_recorder_keeps_a_backlog_deeper_than_1000_samples(ros, tmp_path, depth):
    """Lock-step does not wait for the recorder: a backlog of 1800 samples per topic (the recorder
    stopped, then resumed) must all reach the bag with the default depth (0 = lock-step's 100000);
    depth 1000 is what the recorder had before, and loses the part beyond it. The recorder ends by
    itself (exit_on_run_end) on the run_finished that says how many samples were played: with
    every one in the bag, or once none came for its give-up time, saying how many it lacks."""
    n = 1800  # > 1000, < the test publishers' 2000
    rig = Rig(ros, tmp_path, extra={"use_sim_time": True, "qos_depth": depth, "exit_on_run_end": True})
    os.kill(rig.proc.pid, signal.SIGSTOP)
    try:
        rig.publish(0, n)
        done = String()
        done.data = event("run_finished", "rec-test", sim_time_s=(n - 1) * DT, details={"samples": n})
        rig.events.publish(done)
    finally:
        os.kill(rig.proc.pid, signal.SIGCONT)
    wait_until(lambda: rig.proc.poll() is not None, 60, "the recorder closing its bag by itself",
               tick=lambda: rclpy.spin_once(rig.node, timeout_sec=0.05))
    rc, err = rig.stop(signal.SIGINT)
    assert rc == 0, err
    counts = load_bag(rig.out).topics
    got = len(decode_joint_state(counts[rig.topics[1]])["position"])
    if depth == 0:
        assert got == n
        assert "the run has ended: closing the bag" in err and "SHORT" not in err, err[-2000:]
    else:
        assert got < n  # the old depth: what this test would catch
        assert f"the bag lacks {n - got} of the {n} samples" in err, err[-2000:]


def test_the_progress_file_counts_the_run_messages_written_and_not_the_status_beats(ros, tmp_path):
    """What the launcher's drain budget follows (experiment/recorder_drain.py): the count of run
    messages in the bag, once a second; the /diagnostics beats it records do not move it."""
    from pcatmd_sim.experiment.recorder_drain import read_progress

    progress = tmp_path / "recorder.progress"
    rig = Rig(ros, tmp_path, extra={"topics": [*Rig.RELATIVE, "/diagnostics"],
                                    "progress_file": str(progress)})
    rig.publish(0, N)
    # the run metadata and 2 x N samples
    wait_until(lambda: read_progress(progress) == 2 * N + 1, 30, f"a progress count of {2 * N + 1}",
               alive=(rig.proc,), tick=lambda: rclpy.spin_once(ros, timeout_sec=0.05))
    seen = rig.received
    # two more of the recorder's own beats, recorded on /diagnostics: the count stays
    wait_until(lambda: rig.received >= seen + 2, 30, "two more status beats recorded", alive=(rig.proc,),
               tick=lambda: rclpy.spin_once(ros, timeout_sec=0.05))
    assert read_progress(progress) == 2 * N + 1
    rc, err = rig.stop(signal.SIGINT)
    assert rc == 0, err


def test_sigkill_leaves_a_bag_readable_to_its_last_flush(ros, tmp_path):
    from pcatmd_sim.bags.synth import write_response_bag

    rig = Rig(ros, tmp_path, flush_s=0.2, executor="events")
    rig.publish(0, N)
    rig.wait_received(2 * N)
    wait_until(lambda: durable_messages(rig.out, rig.topics[1]) >= N, 30, f"the first {N} samples flushed")
    rig.publish(N, N + 100)
    rc, _ = rig.stop(signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert not (rig.out / "metadata.yaml").exists()
    bag = load_bag(rig.out)
    assert not bag.complete
    n = len(decode_joint_state(bag.topics[rig.topics[1]])["t"])
    assert N <= n <= N + 100
    run = load_run(rig.out)
    assert any("bag was not closed cleanly; data after t=" in w for w in run.warnings), run.warnings
    # ... and the analysis still evaluates what is there against an uncontrolled partner
    unc = run.response
    write_response_bag(tmp_path / "unc", type(unc)(**{**vars(unc), "case": "uncontrolled"}),
                       _metadata("uncontrolled", "unc"), namespace=rig.ns)
    evaluations, problems = analyze_paths([rig.out, tmp_path / "unc"])
    assert problems == [] and len(evaluations) == 1
    assert any("not closed cleanly" in w for w in evaluations[0].warnings)
    assert evaluations[0].metrics["pca_atmd"].RL1_pct == pytest.approx(0.0, abs=1e-9)  # same signal


def test_recorder_refuses_an_existing_nonempty_output(tmp_path):
    out = tmp_path / "bag"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    env = dict(os.environ, PYTHONPATH=SRC)
    proc = subprocess.run(
        [sys.executable, "-m", "pcatmd_sim.nodes.bag_recorder_node", "--ros-args", "-p", f"output:={out}"],
        env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "exists and is not empty" in lines[0], proc.stderr


def test_diagnostics_of_another_namespace_stay_out_of_the_bag(ros, tmp_path):
    """/diagnostics is global: with two runs in one domain (namespaces /x and /x_b) each node's
    status reaches both recorders. The recorder keeps the statuses of pcatmd nodes in its own
    namespace (children included: an ATMD's atmd_<name>/) and statuses that are no pcatmd node's;
    it leaves out the other namespace's, counts them, and that is no loss."""
    from diagnostic_msgs.msg import DiagnosticStatus

    rig = Rig(ros, tmp_path, extra={"topics": [*Rig.RELATIVE, "/diagnostics"]})
    pub = ros.create_publisher(DiagnosticArray, "/diagnostics", 10)
    own, child = f"pcatmd: {rig.ns}/filter_node", f"pcatmd: {rig.ns}/atmd_floor8/filter_node"
    other, lab = f"pcatmd: {rig.ns}_b/filter_node", "lab: shaker driver"

    def array(*names: str) -> DiagnosticArray:
        return DiagnosticArray(status=[DiagnosticStatus(name=n, message="ok") for n in names])

    spin = lambda: rclpy.spin_once(ros, timeout_sec=0.05)  # noqa: E731
    # The recorder and the rig's own reader.
    wait_until(lambda: pub.get_subscription_count() >= 2, 30, "the recorder subscribed to /diagnostics",
               alive=(rig.proc,), tick=spin)
    for arr in (array(own), array(other), array(child, other, lab), array(other)):
        pub.publish(arr)
    # The recorder's 1 Hz beat says how many it left out.
    wait_until(lambda: rig.foreign_dropped >= 3, 30, "the recorder left out 3 statuses", alive=(rig.proc,),
               tick=spin)
    rc, err = rig.stop(signal.SIGINT)
    ros.destroy_publisher(pub)
    assert rc == 0, err
    assert "no loss" in err and f"3 /diagnostics statuses of pcatmd nodes outside {rig.ns}/ left out" in err
    ts = get_typestore(Stores.ROS2_JAZZY)
    arrays, events = [], []
    with AnyReader([rig.out], default_typestore=ts) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/diagnostics":
                arrays.append([st.name for st in msg.status])
            elif conn.topic == rig.topics[2]:
                events.append(decode(msg.data))
    names = {n for a in arrays for n in a}
    assert [own] in arrays and [child, lab] in arrays  # the mixed array keeps its own and the lab's
    assert other not in names and all(n.startswith(f"pcatmd: {rig.ns}/") or n == lab for n in names), names
    counts = events[-1]["details"]["counts"]["/diagnostics"]
    assert counts["dropped_other_namespaces"] == 2  # arrays holding only the other namespace's
    assert counts["received"] == counts["written"] + 2
