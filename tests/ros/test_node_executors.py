"""Node processes on the chosen executor (parameter ``executor``, default ``events``): every node
ends promptly on SIGTERM and on SIGINT (no hang), a bad executor name is a one-line error, and a
process-per-node lock-step run on the other executor (``single``) equals the offline simulator as
the default one does (tests/ros/test_graph.py). Every wait has a deadline."""

from __future__ import annotations

import signal
import time
import uuid

import pytest
from helpers.paths import sources_first_on_pythonpath

sources_first_on_pythonpath()

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from helpers.wait import wait_until  # noqa: E402
from pcatmd_control.model.complete_model import PAPER_GAINS  # noqa: E402
from pcatmd_control.nodes.spin import DEFAULT_EXECUTOR  # noqa: E402
from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, run_graph, wait_for_exit  # noqa: E402
from pcatmd_sim.plant import offline  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

NODES = [("pcatmd_control", "filter_node"), ("pcatmd_control", "phase_controller_node"),
         ("pcatmd_control", "velocity_predictor_node"), ("pcatmd_sim", "plant_node")]
#: A node that does not end on the signal hangs for good (the old executor's spin ignored it):
#: this deadline (s) only bounds that hang, it is no speed claim.
EXIT_DEADLINE_S = 30.0
START_DEADLINE_S = 60.0


def _node_params(exe: str) -> dict:
    if exe == "plant_node":
        # Wait for a subscriber that never comes: the plant sits in its start-up wait (a timer
        # on the executor), the state a node is in for most of a stopped run.
        # In real time: two lock-step plants in one domain are refused (one /clock per domain).
        return {"record": "el_centro", "duration_s": 1.0, "wait_subscribers": ["nobody:1"],
                "startup_timeout_s": 120.0, "clock": "realtime"}
    return {}


def test_every_node_process_ends_promptly_on_sigterm_and_sigint(paper_config, tmp_path):
    assert DEFAULT_EXECUTOR == "events"
    tag = uuid.uuid4().hex[:8]
    runs = []  # (launcher, exe, signal)
    for sig in (signal.SIGTERM, signal.SIGINT):
        for pkg, exe in NODES:
            ns = f"/pcatmd_exec_{tag}_{sig.name.lower()}_{exe}"
            la = Launcher(paper_config, ns, "modules", tmp_path / f"{sig.name}_{exe}")
            la.start(NodeSpec(pkg, exe, _node_params(exe)))
            runs.append((la, exe, sig))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    probe = rclpy.create_node(f"pcatmd_exec_probe_{tag}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    beats: set[str] = set()
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: beats.update(st.name for st in m.status), 50)
    try:
        # Signal each node only once it spins: its /diagnostics status beat (a timer of its
        # executor) has come, not while Python starts.
        want = {f"pcatmd: {la.namespace}/{exe}" for la, exe, _ in runs}
        wait_until(lambda: want <= beats, START_DEADLINE_S, "every node's status beat",
                   alive=[la.procs[exe] for la, exe, _ in runs], tick=lambda: ex.spin_once(timeout_sec=0.05))
        for la, exe, sig in runs:
            assert la.procs[exe].poll() is None, f"{exe} exited early: {la.log_tail(exe)}"
            la.procs[exe].send_signal(sig)
        t0 = time.monotonic()
        slow = []
        for la, exe, sig in runs:
            code = wait_for_exit(la.procs[exe], max(0.1, t0 + EXIT_DEADLINE_S - time.monotonic()))
            if code != 0:
                slow.append((exe, sig.name, code, la.log_tail(exe, 5)))
        assert not slow, f"not ended with code 0 within {EXIT_DEADLINE_S} s of the signal: {slow}"
    finally:
        probe.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
        for la, _, _ in runs:
            la.stop_all()


def test_an_unknown_executor_is_a_one_line_error(paper_config, tmp_path):
    la = Launcher(paper_config, f"/pcatmd_exec_bad_{uuid.uuid4().hex[:8]}", "modules", tmp_path)
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node", {"executor": "multi"}))
        assert wait_for_exit(proc, 30.0) == 2
        err = la.log_tail("filter_node", 3)
        assert "error: executor: expected one of events, single, got 'multi'" in err
        assert "Traceback" not in err
    finally:
        la.stop_all()


@pytest.mark.parametrize("executor", ["single"])
def test_lockstep_on_the_other_executor_equals_the_offline_simulator(paper_config, specimen, tmp_path,
                                                                     executor):
    """The executor changes when callbacks run, never what they compute (the default executor
    is covered by test_graph.py's equivalence test)."""
    import numpy as np
    from pcatmd_sim.ground_motions import load_record

    record = load_record("el_centro", pga_gal=65, dt=specimen.dt).accel[:300]
    r = run_graph(params_file=paper_config, ground_accel=record, case="pca_atmd",
                  gains=(PAPER_GAINS.Ga, PAPER_GAINS.ga), namespace=f"/pcatmd_exec_{uuid.uuid4().hex[:8]}",
                  mode="modules", run_dir=tmp_path, executor=executor)
    ref = offline.simulate(specimen, record, "pca_atmd", PAPER_GAINS)
    assert r["meta"]["executor"] == executor
    assert r["meta"]["passive_fallback_samples"] == 0 and r["controlled"].all()
    for got, want in ((r["floor_abs_accel"][:, -1], ref.roof_abs_accel), (r["stroke"], ref.stroke[:, 0]),
                      (r["command"], ref.force[:, 0])):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))
    assert all(c == 0 for c in r["exit_codes"].values()), r["exit_codes"]


def test_imu_cdr_bytes_equal_rclpys_serialisation_and_read_back_exactly():
    """The nodes' raw Imu path (imu_cdr) is bit-for-bit rclpy's: reading gives the exact stamp and
    float, writing gives the bytes serialize_message gives, for frame ids of every padding."""
    import random

    from pcatmd_control.nodes.imu_cdr import ImuWriter, frame_id_of, read_imu, unknown_orientation_imu
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu

    rng = random.Random(4)
    for fid in ["", "a", "table", "floor3", "abcdefg", "abcdefgh", "x" * 13]:
        w = ImuWriter(fid)
        for _ in range(20):
            m = unknown_orientation_imu(fid)
            m.header.stamp.sec, m.header.stamp.nanosec = rng.randrange(2**31), rng.randrange(10**9)
            m.linear_acceleration.x = rng.uniform(-1, 1) * 10.0 ** rng.randint(-300, 300)
            raw = serialize_message(m)
            assert read_imu(raw) == (m.header.stamp.sec, m.header.stamp.nanosec, m.linear_acceleration.x)
            assert frame_id_of(raw) == fid.encode()
            out = w.bytes(m.header.stamp.sec, m.header.stamp.nanosec, m.linear_acceleration.x)
            assert out == raw
            back = deserialize_message(out, Imu)
            assert back.linear_acceleration.x == m.linear_acceleration.x and back.header.frame_id == fid
            # REP-145: orientation and angular velocity are not measured (covariance[0] = -1).
            assert back.orientation_covariance[0] == -1.0 and back.angular_velocity_covariance[0] == -1.0
            assert back.linear_acceleration_covariance[0] == 0.0
    with pytest.raises(ValueError):
        read_imu(b"\x00\x00" + raw[2:])  # big-endian CDR is refused (the nodes then deserialise)
