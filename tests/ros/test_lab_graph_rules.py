"""The rules behind a lab's graph, pinned without a running graph (or with one node in-process):
how an input's stamp is taken (new / repeat / back / late), rejected inputs counted and logged once,
the exit code of a signalled launcher, the recorder's topics per actuator, the bag's offered QoS and
``ros_distro``, and the node parameters a lab sets by hand (an integer for a double, the force
limit's descriptor, ``use_sim_time`` on a real-time node, the diagnostics level)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from pcatmd_control.graph.stamps import BACK, LATE, NEW, REPEAT, classify_stamp, within

REPO = Path(__file__).resolve().parents[2]
MS = 1_000_000


def test_a_stamp_is_new_repeat_back_or_late():
    assert classify_stamp(10 * MS, -1) == NEW  # the first sample
    assert classify_stamp(15 * MS, 10 * MS) == NEW
    assert classify_stamp(10 * MS, 10 * MS) == REPEAT  # a lock-step re-send
    assert classify_stamp(5 * MS, 10 * MS) == BACK  # a restarted source, a looped bag
    # Real time: older than the node clock by more than the tolerance is late ...
    assert classify_stamp(100 * MS, 50 * MS, now_ns=111 * MS, tolerance_ns=10 * MS) == LATE
    # ... within it, new; a tolerance of 0.5 s takes samples a driver stamped 10 ms late.
    assert classify_stamp(100 * MS, 50 * MS, now_ns=110 * MS, tolerance_ns=10 * MS) == NEW
    assert classify_stamp(100 * MS, 50 * MS, now_ns=110 * MS, tolerance_ns=500 * MS) == NEW
    assert within(103 * MS, 100 * MS, 5 * MS) and within(97 * MS, 100 * MS, 5 * MS)
    assert not within(106 * MS, 100 * MS, 5 * MS)


def test_one_old_sample_is_a_stray_two_in_a_row_are_a_jump_back():
    from pcatmd_control.graph.stamps import BackStamps

    b = BackStamps()
    assert b.back(25 * MS, "a") is None  # one old sample: wait for the next
    assert b.new() == 1 and b.dropped == 1  # a later one came: it was a stray
    assert b.back(5 * MS, "x") is None
    assert b.back(3 * MS, "y") is None  # earlier than the one before: "x" was a stray too
    assert b.dropped == 2
    assert b.back(4 * MS, "z") == [(3 * MS, "y"), (4 * MS, "z")]  # a series going on: a jump back
    assert b.pending == [] and b.new() == 0


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)


def test_rejected_inputs_are_counted_each_and_logged_once_per_reason_past_a_rate():
    from pcatmd_control.nodes.diagnostics import RejectCounter

    log = _Logger()
    rc = RejectCounter(log, "command")
    for _ in range(RejectCounter.LOG_COUNT - 1):
        rc.reject("stamp_outside_tolerance", "stamped 3 s off")
    assert log.lines == []  # a few are no pattern yet
    for _ in range(100):
        rc.reject("stamp_outside_tolerance", "stamped 3 s off")
    rc.reject("non_finite", "NaN effort")
    assert rc.total == 100 + RejectCounter.LOG_COUNT
    assert rc.counts == {"stamp_outside_tolerance": 100 + RejectCounter.LOG_COUNT - 1, "non_finite": 1}
    assert len(log.lines) == 1 and "stamp_outside_tolerance" in log.lines[0] and "3 s off" in log.lines[0]


def test_a_signalled_launcher_exits_128_plus_the_signal():
    from pcatmd_sim.experiment.stop_signals import Interrupted, exit_code

    assert exit_code(Interrupted("x", signal.SIGTERM)) == 143
    assert exit_code(Interrupted("x", signal.SIGINT)) == 130
    assert exit_code(Interrupted("x", signal.SIGHUP)) == 129
    assert exit_code(KeyboardInterrupt()) == 130  # a plain Ctrl-C


def test_a_force_mode_run_neither_records_nor_waits_for_velocity_reference(tmp_path):
    from pcatmd_sim.experiment.launcher import recorder_params, wait_list

    force = recorder_params(tmp_path / "b", "mcap", 3, None, "force")["topics"]
    servo = recorder_params(tmp_path / "b", "mcap", 3, None, "servo_velocity")["topics"]
    assert "atmd/velocity_reference" not in force and "atmd/force_command" in force
    assert "atmd/velocity_reference" in servo
    multi = recorder_params(tmp_path / "b", "mcap", 10, [("atmd_a/", 10), ("atmd_b/", 9)], "force")["topics"]
    assert not [t for t in multi if t.endswith("velocity_reference")]
    assert "atmd_a/force_command" in multi and "atmd_b/force_command" in multi
    assert not [w for w in wait_list("pca_atmd", "force", True, 3) if "velocity_reference" in w]
    assert "atmd/velocity_reference:2" in wait_list("pca_atmd", "servo_velocity", True, 3)


def test_the_bag_metadata_says_jazzy_and_keeps_the_offered_qos(tmp_path):
    """metadata.yaml in rosbag2 Jazzy's format: ``ros_distro: jazzy``, and each topic's offered
    QoS profiles (transient-local metadata, a command writer's liveliness lease)."""
    from pcatmd_control.nodes.qos import METADATA_QOS, command_qos
    from pcatmd_sim.bags.writer import BagWriter
    from pcatmd_sim.nodes.bag_recorder_node import contract_offered_qos, rclpy_bag_qos
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosLiveliness
    from rosbags.typesys import Stores, get_typestore

    assert contract_offered_qos("experiment/run_metadata", "lockstep") is METADATA_QOS
    assert contract_offered_qos("atmd_floor9/experiment/run_metadata", "realtime") is METADATA_QOS
    assert contract_offered_qos("no/such/topic", "lockstep") is None
    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.add_topic("/r/experiment/run_metadata", "std_msgs/msg/String", [rclpy_bag_qos(METADATA_QOS)])
        w.add_topic("/r/atmd/force_command", "sensor_msgs/msg/JointState",
                    [rclpy_bag_qos(command_qos("lockstep"))])
        w.write("/r/experiment/run_metadata", 1, b"\x00\x01\x00\x00\x03\x00\x00\x00{}\x00")
    text = (bag / "metadata.yaml").read_text()
    assert "ros_distro: jazzy" in text and "rosbags" not in text.split("ros_distro:")[1].splitlines()[0]
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    (meta,) = qos["/r/experiment/run_metadata"]
    assert meta.durability == QosDurability.TRANSIENT_LOCAL and meta.depth == 1
    (cmd,) = qos["/r/atmd/force_command"]
    assert cmd.liveliness == QosLiveliness.MANUAL_BY_TOPIC
    assert (cmd.liveliness_lease_duration.sec, cmd.liveliness_lease_duration.nsec) == (1, 0)
    assert (cmd.deadline.sec, cmd.deadline.nsec) == (0, 0)  # rmw's "default": not set


# --- one node in-process ------------------------------------------------------------------------

@pytest.fixture
def ros_context():
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_an_integer_set_on_a_double_parameter_is_taken_as_a_double(ros_context):
    """``ros2 param set NODE gains.Ga 400`` sends an INTEGER; ``-p gains.Ga:=400`` was always taken."""
    from pcatmd_control.nodes.phase_controller_node import PhaseControllerNode
    from rclpy.parameter import Parameter

    node = PhaseControllerNode(context=ros_context)
    try:
        (res,) = node.set_parameters([Parameter("gains.Ga", Parameter.Type.INTEGER, 400)])
        assert res.successful, res.reason
        value = node.get_parameter("gains.Ga")
        assert value.type_ == Parameter.Type.DOUBLE and value.value == 400.0
        assert node.law.gains.Ga == 400.0
        # A string is still refused (only an integer is a number).
        (res,) = node.set_parameters([Parameter("gains.Ga", Parameter.Type.STRING, "400")])
        assert not res.successful
    finally:
        node.destroy_node()


def test_force_limit_n_is_described_as_it_is_checked_from_zero_to_inf(ros_context):
    from pcatmd_control.nodes.phase_controller_node import PhaseControllerNode
    from rclpy.parameter import Parameter

    node = PhaseControllerNode(context=ros_context)
    try:
        d = node.describe_parameter("force_limit_n")
        (rng,) = d.floating_point_range  # 0 = the specimen's motor_force_n, .inf = no clamp
        assert rng.from_value == 0.0 and rng.to_value == math.inf
        (res,) = node.set_parameters([Parameter("force_limit_n", Parameter.Type.DOUBLE, -1.0)])
        assert not res.successful and "force_limit_n" in res.reason
        (res,) = node.set_parameters([Parameter("force_limit_n", Parameter.Type.DOUBLE, 0.0)])
        assert res.successful and node.interlock.settings.force_limit_n == 200.0
        (res,) = node.set_parameters([Parameter("force_limit_n", Parameter.Type.DOUBLE, math.inf)])
        assert res.successful
    finally:
        node.destroy_node()


def _run_node(exe: str, *ros_args: str) -> subprocess.CompletedProcess:
    pkg = "pcatmd_control" if exe != "plant_node" else "pcatmd_sim"
    return subprocess.run([sys.executable, "-m", f"{pkg}.nodes.{exe}", "--ros-args", *ros_args],
                          capture_output=True, text=True, timeout=120, cwd=REPO)


@pytest.mark.parametrize("exe", ["filter_node", "phase_controller_node"])
def test_use_sim_time_on_a_realtime_node_is_one_line_and_exit_2(exe):
    r = _run_node(exe, "-p", "clock:=realtime", "-p", "use_sim_time:=true")
    assert r.returncode == 2, r.stderr[-1500:]
    assert "Traceback" not in r.stderr
    (line,) = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert "use_sim_time" in line and "clock:=realtime" in line


def test_a_negative_force_limit_n_at_start_is_one_line_and_exit_2():
    r = _run_node("phase_controller_node", "-p", "force_limit_n:=-1.0")
    assert r.returncode == 2, r.stderr[-1500:]
    assert "Traceback" not in r.stderr and "force_limit_n: -1 is outside [0, inf]" in r.stderr


def test_diagnostics_level_is_the_highest_of_state_and_conditions_and_figures_are_values(ros_context):
    """A stroke WARN while the node's state is ERROR (passive fallback) still says ERROR; the
    condition is listed in values[], with the figures, never in the message."""
    from pcatmd_control.nodes.diagnostics import ERROR, OK, WARN
    from pcatmd_control.nodes.filter_node import FilterNode

    node = FilterNode(context=ros_context)
    try:
        node.set_status(ERROR, "passive TMD fallback")
        node.set_condition("stroke_limit", WARN, "stroke beyond stroke_limit_m")
        assert node.status_level() == (2, "passive TMD fallback")
        node.set_status(OK, "ok")
        assert node.status_level() == (1, "stroke beyond stroke_limit_m")
        node.clear_condition("stroke_limit")
        assert node.status_level() == (0, "ok")
        # A node that drops most of what it receives says so at the beat.
        for _ in range(30):
            node.count_input(False)
        node.count_input(True)
        node._check_input_use()
        assert node.status_level()[0] == 1 and "dropping most" in node.status_level()[1]
        for _ in range(30):
            node.count_input(False)
        node._check_input_use()
        assert node.status_level() == (2, "dropping all of its input")
        for _ in range(30):
            node.count_input(True)
        node._check_input_use()
        assert node.status_level() == (0, "ok")
    finally:
        node.destroy_node()
