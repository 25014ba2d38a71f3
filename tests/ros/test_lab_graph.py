"""A lab's ROS 2 graph around the nodes: a third-party IMU driver publishing with
``qos_profile_sensor_data`` (best effort) and ``ros2 topic pub`` feed the filter; ``ros2 topic pub``
force commands, stamped with the writer's own clock, drive a real-time plant; stamps that jump back
reset the filter with a WARN; late stamps are taken within ``late_tolerance_s`` and a node that drops
all its input says ERROR. Every wait counts events against a deadline; nothing is timed."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from helpers.ros import FilterProbe as _Probe
from helpers.ros import fresh_namespace
from helpers.wait import wait_until
from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, load_result, wait_for_exit

REPO = Path(__file__).resolve().parents[2]


def _ns() -> str:
    return fresh_namespace("pcatmd_conv")


#: A real-time filter taking a sample up to 1 s late (a loaded machine delays deliveries); its
#: sensor_qos is the default (auto), which takes best-effort and reliable writers alike.
REALTIME_TOLERANT = {"clock": "realtime", "late_tolerance_s": 1.0}


def _values(st) -> dict[str, str]:
    return {kv.key: kv.value for kv in st.values}


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _ros2(ros2: str, *args: str, log: Path) -> subprocess.Popen:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return subprocess.Popen([ros2, *args], cwd=REPO, env=env, stdout=log.open("wb"), stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def test_the_default_filter_takes_a_best_effort_imu_driver_and_a_reliable_writer_together(
        paper_config, tmp_path):
    """No ``sensor_qos`` set: an IMU driver on ``qos_profile_sensor_data`` (best effort, keep 5) is
    matched -- the reader turns best effort and says so in one line -- and a reliable writer on the
    same topic stays matched: samples of both are filtered. With ``sensor_qos:=reliable`` the
    driver is not matched and the filter names the parameter that takes it."""
    from pcatmd_control.nodes.base import stamp_ns
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    ns = _ns()
    probe = _Probe(ns)
    driver = probe.node.create_publisher(Imu, f"{ns}/floor3/acceleration", qos_profile_sensor_data)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        plain = la.start(NodeSpec("pcatmd_control", "filter_node",
                                  {**REALTIME_TOLERANT, "sensor_qos": "reliable"}))
        probe.spin_until(lambda: "sensor_qos:=auto or best_effort" in la.log_tail("filter_node", 20), 60,
                         "the reliable filter naming the parameter", plain)
        assert driver.get_subscription_count() == 0
        la.stop_all()
        proc = la.start(NodeSpec("pcatmd_control", "filter_node", REALTIME_TOLERANT))
        probe.spin_until(lambda: driver.get_subscription_count() > 0
                         and probe.pub.get_subscription_count() > 0 and probe.sub.get_publisher_count() > 0,
                         60, "the best-effort driver and the reliable writer matched with the filter", proc)
        sent: dict[str, set[int]] = {"driver": set(), "reliable": set()}
        got = {"driver": 0, "reliable": 0}
        sent_n = [0]

        def send_next() -> None:  # the two writers in turn, one sample each look
            who, pub = (("driver", driver), ("reliable", probe.pub))[sent_n[0] % 2]
            stamp = probe.now_ns()
            sent[who].add(stamp)
            pub.publish(probe.imu(stamp, 0.1))
            probe.spin_for(0.005)
            sent_n[0] += 1

        def ten_each() -> bool:
            stamps = {stamp_ns(m.header.stamp) for m in probe.out}
            got.update({w: len(stamps & s) for w, s in sent.items()})
            return min(got.values()) >= 10

        wait_until(ten_each, 60, "10 samples filtered per writer", alive=(proc,), tick=send_next)
        assert {stamp_ns(m.header.stamp) for m in probe.out} <= sent["driver"] | sent["reliable"]
        log = la.log_tail("filter_node", 30)
        log = log[log.rindex("ready "):]  # the default filter's lines (the log file holds both runs)
        assert log.count("its reader is best effort from now on") == 1, log
        assert "not matched" not in log, log
    finally:
        la.stop_all()
        probe.close()


def test_ros2_topic_pub_imu_with_sensor_data_qos_feeds_the_filter(ros2_cli, paper_config, tmp_path):
    ns = _ns()
    probe = _Probe(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    pub = None
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node", REALTIME_TOLERANT))
        pub = _ros2(ros2_cli, "topic", "pub", "-r", "50", "--qos-profile", "sensor_data",
                    f"{ns}/floor3/acceleration", "sensor_msgs/msg/Imu",
                    "{header: {stamp: now, frame_id: imu_link}, linear_acceleration: {x: 0.5}}",
                    log=tmp_path / "pub.log")
        probe.spin_until(lambda: len(probe.out) >= 10, 90, "10 samples of `ros2 topic pub` filtered", proc)
        assert {m.header.frame_id for m in probe.out} == {"imu_link"}  # the driver's header, kept
    finally:
        if pub is not None:
            _stop(pub)
        la.stop_all()
        probe.close()


@pytest.mark.parametrize("qos_args", [(), ("--qos-profile", "sensor_data")], ids=["reliable", "best_effort"])
def test_ros2_topic_pub_force_commands_drive_a_realtime_plant(ros2_cli, paper_config, tmp_path, qos_args):
    """``ros2 topic pub -r 50 atmd/force_command`` (default QoS, or best effort: no liveliness lease,
    stamps from its own clock), the plant's ``sensor_qos`` not set: matched, and each command is
    applied to the sample its stamp is within ``command_stamp_tolerance_s`` of; between two
    commands the last one is held."""
    ns = _ns()
    n = 600  # 3 s at 200 Hz
    np.save(tmp_path / "rec.npy", 0.5 * np.sin(np.arange(n) * 0.05))
    la = Launcher(paper_config, ns, "modules", tmp_path)
    pub = None
    try:
        pub = _ros2(ros2_cli, "topic", "pub", "-r", "50", *qos_args, f"{ns}/atmd/force_command",
                    "sensor_msgs/msg/JointState", "{header: {stamp: now}, name: [atmd3], effort: [10.0]}",
                    log=tmp_path / "pub.log")
        # command_timeout_s 1 s: what is pinned is that these commands are taken at all (a loaded
        # machine may delay a 50 Hz writer by more than the default 0.2 s now and then).
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "clock": "realtime", "case": "pca_atmd", "record_file": str(tmp_path / "rec.npy"),
            "result_file": str(tmp_path / "res.npz"), "command_timeout_s": 1.0, "startup_timeout_s": 60.0}))
        assert wait_for_exit(plant, 180) == 0, la.log_tail("plant_node", 30)
    finally:
        if pub is not None:
            _stop(pub)
        la.stop_all()
    r = load_result(tmp_path / "res.npz")
    controlled = r["controlled"]
    assert controlled.sum() > n // 2, (int(controlled.sum()), r["meta"])
    np.testing.assert_array_equal(r["command"][controlled], 10.0)
    log = la.log_tail("plant_node", 60)
    assert "offering no liveliness lease" in log  # the open reader took the writer, and said so
    assert "incompatible QoS" not in log
    assert ("its reader is best effort from now on" in log) == bool(qos_args), log


def test_stamps_that_jump_back_reset_the_filter_and_say_warn_a_stray_old_one_is_dropped(
        paper_config, specimen, tmp_path):
    """Stamps 1..30, one stray old sample (25) and 31: the stray is dropped and counted, nothing
    reset. Then the source restarts: 1..10 again. That series is filtered from fresh registers
    (equal to a new IirFilter), the jump counted and logged, and the status WARN."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from pcatmd_control.filter.iir_filter import IirFilter
    from pcatmd_control.nodes.base import sample_ns

    ns = _ns()
    probe = _Probe(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    rng = np.random.default_rng(3)
    first, second = rng.normal(0, 1, 31), rng.normal(0, 1, 10)
    stamps = [*range(1, 31), 25, 31]
    values = [*first[:30], 9.0, first[30]]
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node", {}))
        probe.spin_until(lambda: probe.pub.get_subscription_count() > 0
                         and probe.sub.get_publisher_count() > 0, 60, "filter matched", proc)
        for series, total in ((list(zip(stamps, values, strict=True)), 31),
                              (list(zip(range(1, 11), second, strict=True)), 41)):
            for k, x in series:
                probe.pub.publish(probe.imu(sample_ns(k, specimen.dt), float(x)))
            probe.spin_until(lambda total=total: len(probe.out) >= total, 60, f"{total} filtered", proc)
        probe.spin_until(lambda: any(st.level == DiagnosticStatus.WARN and "jumped back" in st.message
                                     for _, st in probe.diag), 30, "WARN on /diagnostics", proc)
        probe.spin_until(lambda: probe.last_value("time_jumps_back") == "1"
                         and probe.last_value("out_of_order_dropped") == "1", 30, "counted", proc)
        assert "input stamps jumped back" in la.log_tail("filter_node", 30)  # one rclpy line: /rosout
    finally:
        la.stop_all()
        probe.close()
    before = IirFilter(specimen.filter.sos)
    assert [m.linear_acceleration.x for m in probe.out[:31]] == [before.step(float(x)) for x in first]
    fresh = IirFilter(specimen.filter.sos)
    assert [m.linear_acceleration.x for m in probe.out[31:]] == [fresh.step(float(x)) for x in second]


def _late_run(paper_config: Path, tmp_path: Path, tol: float) -> tuple[int, object | None]:
    """Feed a real-time filter (``late_tolerance_s`` = ``tol``) samples stamped 10 ms before they
    are sent: until it has filtered 20 (tol > 0) or says ERROR (tol 0). (filtered, ERROR status)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    ns = _ns()
    probe = _Probe(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node",
                                 {"clock": "realtime", "late_tolerance_s": tol}))
        probe.spin_until(lambda: probe.pub.get_subscription_count() > 0
                         and probe.sub.get_publisher_count() > 0, 60, "filter matched", proc)

        def error():
            return next((st for _, st in probe.diag if st.level == DiagnosticStatus.ERROR), None)

        def send_late() -> None:  # one sample stamped 10 ms before it is sent
            probe.pub.publish(probe.imu(probe.now_ns() - 10_000_000, 0.1))
            probe.spin_for(0.005)

        wait_until(lambda: error() if tol == 0 else len(probe.out) >= 20, 60,
                   f"tol {tol}: " + ("the ERROR status" if tol == 0 else "20 samples filtered"),
                   alive=(proc,), tick=send_late)
        return len(probe.out), error()
    finally:
        la.stop_all()
        probe.close()


def test_late_samples_are_taken_within_late_tolerance_s_and_dropping_all_is_an_error(paper_config, tmp_path):
    """Samples stamped 10 ms before they are sent: with the default tolerance (one period, 5 ms)
    every one is dropped and the filter says ERROR (not OK); with late_tolerance_s 0.5 they are
    filtered."""
    filtered, st = _late_run(paper_config, tmp_path / "default", 0.0)
    assert filtered == 0 and st is not None
    assert st.message == "dropping all of its input"
    assert int(_values(st)["stale_samples_dropped"]) >= 10
    filtered, _ = _late_run(paper_config, tmp_path / "tolerant", 0.5)
    assert filtered >= 20


def test_a_realtime_run_bag_holds_at_most_150_diagnostics_a_minute_per_node(tmp_path):
    """A 15 s real-time run with the recorder: per node, the bag's /diagnostics messages scaled to
    60 s stay <= 150 (a 1 Hz beat plus changes of level; the figures are values, so a new stroke
    is no new message). Each status names its node, and the plant's values carry its counters."""
    from collections import Counter

    from pcatmd_control.model.complete_model import PAPER_GAINS
    from pcatmd_sim.experiment.single_run import run_one
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    duration = 15.0
    run_one({"record": "el_centro", "pga_gal": 65.0, "case": "pca_atmd", "gains": PAPER_GAINS,
             "clock": "realtime", "actuator": "force", "bag_path": str(tmp_path / "bag"),
             "launch": "modules", "duration_s": duration, "run_dir": str(tmp_path / "logs")})
    per_node: Counter[str] = Counter()
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    plant_values: dict[str, str] = {}
    with AnyReader([tmp_path / "bag"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == "/diagnostics"]
        for conn, t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                per_node[st.name] += 1
                first.setdefault(st.name, t)
                last[st.name] = t
                if st.name.endswith("/plant_node"):
                    plant_values = {kv.key: kv.value for kv in st.values}
    # Per minute of each node's own span in the bag (the run plus its start and end), at least
    # the played duration.
    per_minute = {n: c * 60 / max(duration, (last[n] - first[n]) * 1e-9) for n, c in per_node.items()}
    print({n: round(r) for n, r in per_minute.items()})
    assert {n.rsplit("/", 1)[1] for n in per_node} >= {"plant_node", "filter_node", "phase_controller_node"}
    assert all(r <= 150 for r in per_minute.values()), per_node
    assert "passive_fallback_samples" in plant_values  # the figures are values[]


def test_a_lockstep_plant_tells_a_leaseless_writer_by_the_command_timeout_and_logs_its_rejects(
        ros2_cli, paper_config, tmp_path):
    """Lock-step with only ``ros2 topic pub`` on the command topic: its stamps are its own clock,
    not the plant's samples, so every command is rejected -- counted per reason and logged once;
    the writer offers no liveliness lease, so the plant does not wait ``stall_timeout_s`` for it:
    the command timeout puts the ATMD on the passive TMD, and the log says why."""
    ns = _ns()
    n = 100
    np.save(tmp_path / "rec.npy", 0.5 * np.sin(np.arange(n) * 0.05))
    la = Launcher(paper_config, ns, "modules", tmp_path)
    pub = None
    try:
        pub = _ros2(ros2_cli, "topic", "pub", "-r", "50", f"{ns}/atmd/force_command",
                    "sensor_msgs/msg/JointState", "{header: {stamp: now}, name: [atmd3], effort: [10.0]}",
                    log=tmp_path / "pub.log")
        # The plant starts once the writer is on the graph (wait_subscribers: the topic's readers
        # other than its own are none, so wait for the writer through the rejects instead).
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "clock": "lockstep", "case": "pca_atmd", "record_file": str(tmp_path / "rec.npy"),
            "result_file": str(tmp_path / "res.npz"), "command_timeout_s": 0.05, "stall_timeout_s": 600.0,
            "startup_timeout_s": 5.0, "start_delay_s": 3.0}))
        assert wait_for_exit(plant, 180) == 0, la.log_tail("plant_node", 30)
    finally:
        if pub is not None:
            _stop(pub)
        la.stop_all()
    r = load_result(tmp_path / "res.npz")
    assert not r["controlled"].any()  # never a command of a sample: passive throughout
    assert r["meta"]["rejected_command_reasons"].get("stamp_not_a_sample", 0) >= 5, r["meta"]
    log = la.log_tail("plant_node", 80)
    assert "its writer offers no liveliness lease" in log, log
    assert log.count("commands rejected (stamp_not_a_sample") == 1, log  # once, with the reason


def test_an_atmd_node_set_s_names_follow_its_namespace_and_remap_one_level_each(repo_root, tmp_path):
    """A filter of the 3-ATMD config (``atmd:=floor8``) in its namespace ``atmd_floor8``, its input
    remapped with ``-r acceleration:=/imu/floor8``: it reads the driver's topic and publishes
    ``<run>/atmd_floor8/acceleration/filtered`` (no floor or atmd level repeated)."""
    from pcatmd_control.nodes.base import sample_ns
    from pcatmd_control.nodes.qos import data_qos
    from sensor_msgs.msg import Imu

    class Remapped(Launcher):
        def command(self, spec):
            return [*super().command(spec), "-r", "acceleration:=/imu/floor8"]

    ns = _ns()
    probe = _Probe(ns)
    out: list = []
    driver = probe.node.create_publisher(Imu, "/imu/floor8", data_qos())
    sub = probe.node.create_subscription(Imu, f"{ns}/atmd_floor8/acceleration/filtered", out.append,
                                         data_qos())
    la = Remapped(repo_root / "config" / "sadek_10storey_3atmd.yaml", ns, "modules", tmp_path)
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node", {"atmd": "floor8"},
                                 namespace="atmd_floor8"))
        probe.spin_until(lambda: driver.get_subscription_count() > 0 and sub.get_publisher_count() > 0, 60,
                         "the remapped filter matched on both sides", proc)
        for k in range(1, 11):
            driver.publish(probe.imu(sample_ns(k, 0.005), 0.1 * k))
        probe.spin_until(lambda: len(out) >= 10, 60, "10 samples filtered", proc)
        names = {n for n, _ in probe.node.get_topic_names_and_types() if n.startswith(f"{ns}/atmd_floor8/")}
        assert names == {f"{ns}/atmd_floor8/acceleration/filtered"}, names  # its only topic there
    finally:
        la.stop_all()
        probe.close()


def test_the_recorder_records_a_best_effort_driver_started_after_it(paper_config, tmp_path):
    """The recorder's reader of ``floor3/acceleration`` is made before any writer (reliable); an
    IMU driver on ``qos_profile_sensor_data`` started later is matched all the same (the reader
    turns best effort, one log line) and its samples are in the bag. (A reader's QoS chosen from
    the writers there when it was made did not match a driver started after it.)"""
    from pcatmd_sim.bags.reader import decode_imu, load_bag
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    ns = _ns()
    probe = _Probe(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        rec = la.start(NodeSpec("pcatmd_sim", "bag_recorder_node", {
            "output": str(tmp_path / "bag"), "topics": ["floor3/acceleration"]}))
        # the probe's reliable writer on the topic is matched: the recorder's reader is made
        probe.spin_until(lambda: probe.pub.get_subscription_count() > 0, 60, "the recorder's reader made",
                         rec)
        driver = probe.node.create_publisher(Imu, f"{ns}/floor3/acceleration", qos_profile_sensor_data)
        probe.spin_until(lambda: driver.get_subscription_count() > 0, 60, "the driver matched", rec)
        sent = set()
        for _ in range(100):
            stamp = probe.now_ns()
            sent.add(stamp)
            driver.publish(probe.imu(stamp, 0.2))
            probe.spin_for(0.005)
        log = la.log_tail("bag_recorder_node", 30)
    finally:
        la.stop_all()
        probe.close()
    assert "its reader is best effort from now on" in log, log
    bag = load_bag(tmp_path / "bag")
    got = decode_imu(bag.topics[f"{ns}/floor3/acceleration"])["stamp_ns"]
    assert len(got) > 0 and {int(s) for s in got} <= sent, (len(got), len(sent))
