"""The whole node graph over short records, one process per node (and composed): the distributed
controller equals the offline simulator; the controller can die and come back; nothing hangs."""

from __future__ import annotations

import contextlib
import time
import uuid

import numpy as np
import pytest
from helpers.paths import sources_first_on_pythonpath
from helpers.ros import probe_node
from helpers.wait import wait_until

sources_first_on_pythonpath()

from pcatmd_control.model.complete_model import PAPER_GAINS  # noqa: E402
from pcatmd_sim.experiment.composed import run_composed  # noqa: E402
from pcatmd_sim.experiment.launcher import (  # noqa: E402
    Launcher,
    NodeSpec,
    load_result,
    run_graph,
    wait_for_exit,
    wait_list,
)
from pcatmd_sim.plant import offline  # noqa: E402
from pcatmd_sim.plant.sensor_noise import accelerometer_noise  # noqa: E402


@pytest.fixture(scope="module")
def record(specimen):
    """The first 4 s of El Centro at 65 gal (the strong part starts at once)."""
    from pcatmd_sim.ground_motions import load_record

    return load_record("el_centro", pga_gal=65, dt=specimen.dt).accel[:800]


def _ns() -> str:
    return f"/pcatmd_test_{uuid.uuid4().hex[:8]}"


def _assert_equal(got, want, what):
    scale = np.max(np.abs(want))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * scale, err_msg=what)


def test_lockstep_force_mode_equals_the_offline_simulator(paper_config, specimen, record, tmp_path):
    """Process per node, noise and friction off: roof acceleration, stroke and force to 1e-9."""
    r = run_graph(params_file=paper_config, ground_accel=record, case="pca_atmd", gains=(PAPER_GAINS.Ga,
                  PAPER_GAINS.ga), namespace=_ns(), mode="modules", run_dir=tmp_path)
    ref = offline.simulate(specimen, record, "pca_atmd", PAPER_GAINS)
    assert r["meta"]["executor"] == "events"  # the default node executor (test_node_executors.py)
    assert r["meta"]["passive_fallback_samples"] == 0 and r["controlled"].all()
    _assert_equal(r["floor_abs_accel"][:, -1], ref.roof_abs_accel, "roof absolute acceleration")
    _assert_equal(r["stroke"], ref.stroke[:, 0], "stroke")
    _assert_equal(r["command"], ref.force[:, 0], "force")
    assert all(c == 0 for c in r["exit_codes"].values()), r["exit_codes"]


def test_composed_graph_with_noise_equals_the_offline_simulator(paper_config, specimen, record, tmp_path):
    """All nodes on one EventsExecutor, seeded noise on: the same numbers as offline."""
    rec = tmp_path / "rec.npy"
    np.save(rec, record)
    out = tmp_path / "res.npz"
    for case in ("pca_atmd", "uncontrolled"):
        health = run_composed(paper_config, {"case": case, "record_file": str(rec), "result_file": str(out),
                                             "noise_seed": 11}, namespace=_ns(), timeout_s=120)
        assert health["samples"] == record.size
        r = load_result(out)
        noise = accelerometer_noise(record.size, seed=11) if case == "pca_atmd" else None
        ref = offline.simulate(specimen, record, case, PAPER_GAINS, noise=noise)
        _assert_equal(r["floor_abs_accel"], ref.floor_abs_accel, f"{case}: floor accelerations")
        if case == "pca_atmd":
            _assert_equal(r["measured_accel"], ref.measured_accel[:, 0], "measured acceleration")
            _assert_equal(r["command"], ref.force[:, 0], "force")


def test_servo_velocity_mode_tracks_the_reference(paper_config, specimen, record, tmp_path):
    r = run_graph(params_file=paper_config, ground_accel=record[:400], case="pca_atmd",
                  actuator="servo_velocity", friction=True, namespace=_ns(), mode="modules", run_dir=tmp_path)
    assert r["controlled"].all()
    err = np.nanmax(np.abs(r["tracking_error"]))
    assert 0 < err < 0.010  # the paper's Fig. 15: 0.010 m/s maximum
    assert np.all(np.isfinite(r["v_ref"]))


def test_realtime_mode_records_latency_and_counts_every_late_answer_as_a_miss(paper_config, record, tmp_path):
    """Real time: every sample is played on the wall clock, each answered command's latency is
    recorded against its sample, and every answer later than its period is a counted deadline
    miss. Counts only: how fast the machine answers is `pcatmd benchmark ros`'s to measure."""
    n = 300
    r = run_graph(params_file=paper_config, ground_accel=record[:n], case="pca_atmd", clock="realtime",
                  namespace=_ns(), mode="modules", run_dir=tmp_path)
    meta, lat = r["meta"], r["latency_s"]
    assert meta["samples"] == n and lat.shape == (n,)
    # Wall-clock ticks start once the loop has answered sample 0 end to end: it has a latency.
    assert np.isfinite(lat[0]) and lat[0] > 0
    answered = lat[np.isfinite(lat)]
    assert np.all(answered > 0)
    # A command older than one period is dropped and its tick counts a miss (samples 1.. only:
    # sample 0 is the handshake's, answered before the ticks start).
    late = int(np.sum(lat[1:] > 0.005))
    assert late <= meta["deadline_misses"] <= n
    # Paced by the plant's Δt timer on the steady clock: at most one sample a tick, so the n - 1
    # samples after sample 0 took at least n - 1 ticks (the handshake's ticks come on top).
    assert meta["realtime_ticks"] >= n - 1


class _Watch:
    """A probe node on the run's namespace: the plant's events and the controller's commands."""

    def __init__(self, ns: str) -> None:
        from pcatmd_control.nodes.qos import EVENTS_QOS, data_qos
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self._stack = contextlib.ExitStack()
        self.node, self.ex = self._stack.enter_context(probe_node("watch"))
        self.events: list[tuple[float, str]] = []
        self.commands = 0
        self.node.create_subscription(String, f"{ns}/experiment/events",
                                      lambda m: self.events.append((time.monotonic(), m.data)), EVENTS_QOS)
        self.node.create_subscription(JointState, f"{ns}/atmd/force_command", self._on_command, data_qos(),
                                      raw=True)

    def _on_command(self, raw: bytes) -> None:
        self.commands += 1

    def event_time(self, name: str, after: float = 0.0) -> float | None:
        import json

        for t, text in self.events:
            if t >= after and json.loads(text).get("event") == name:
                return t
        return None

    def event(self, name: str, after: float = 0.0) -> dict | None:
        import json

        for t, text in self.events:
            if t >= after and json.loads(text).get("event") == name:
                return json.loads(text)
        return None

    def wait(self, cond, timeout: float, what: str, procs=()) -> None:
        wait_until(cond, timeout, what, alive=procs, tick=lambda: self.ex.spin_once(timeout_sec=0.02))

    def close(self) -> None:
        self._stack.close()


def test_killed_controller_leaves_the_plant_passive_and_a_restart_resumes(paper_config, specimen, tmp_path):
    """SIGKILL the controller mid-run: the plant goes on as a passive TMD (u = 0), says so, and
    takes control back when a new controller answers. Every step waits on an event (the plant's
    run_started / fallback_passive / control_resumed, the controller's commands), never on time."""
    from pcatmd_sim.ground_motions import load_record

    # 20 s of record: while passive the plant plays at most 20 samples/s (fallback_wait_s 0.05 s),
    # so the restarted controller has more than a minute to come back even on a loaded machine,
    # and what is left after it runs in lock-step (a longer record only costs time).
    xg = np.resize(load_record("el_centro", pga_gal=65, dt=specimen.dt).accel, 4000)
    np.save(tmp_path / "rec.npy", xg)
    ns = _ns()
    watch = _Watch(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        la.start(NodeSpec("pcatmd_control", "filter_node", {"use_sim_time": True}))
        ctrl = la.start(NodeSpec("pcatmd_control", "phase_controller_node", {"use_sim_time": True}))
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "record_file": str(tmp_path / "rec.npy"), "result_file": str(tmp_path / "res.npz"),
            # The default command_timeout_s: a node stalled by a busy machine is waited for while
            # its command writer is alive (test_lockstep_stall.py); only the kill loses it.
            "use_sim_time": True, "fallback_wait_s": 0.05,
            # ... and this test's probe on the events and the commands, so it misses none of them.
            "wait_subscribers": [*wait_list("pca_atmd", "force", False, 3), "experiment/events:1",
                                 "atmd/force_command:2"]}))
        watch.wait(lambda: watch.event_time("run_started") is not None, 60, "run_started", [plant])
        watch.wait(lambda: watch.commands >= 200, 60, "200 commands", [plant, ctrl])
        la.kill("phase_controller_node")
        killed = time.monotonic()
        watch.wait(lambda: watch.event_time("fallback_passive", killed) is not None, 60, "fallback", [plant])
        # Lock-step waits for a late command only while its writer is alive: the kill is seen as
        # the writer gone (its liveliness lost), not as a stall waited out (stall_timeout_s).
        reason = watch.event("fallback_passive", killed)["reason"]
        assert "its writer is gone (liveliness lost" in reason, reason
        print(f"fallback {watch.event_time('fallback_passive', killed) - killed:.2f} s after the kill")
        t_restart = time.monotonic()
        la.start(NodeSpec("pcatmd_control", "phase_controller_node", {"use_sim_time": True}))
        watch.wait(lambda: watch.event_time("control_resumed", t_restart) is not None, 60, "control_resumed",
                   [plant])
        took = watch.event_time("control_resumed", t_restart) - t_restart
        print(f"restarted controller took over {took:.2f} s after its process start")
        assert wait_for_exit(plant, 120) == 0
    finally:
        codes = la.stop_all()
        watch.close()
    assert all(c is not None for c in codes.values())
    r = load_result(tmp_path / "res.npz")
    c = r["controlled"]
    assert r["meta"]["fallback_events"] >= 1
    # The passive stretches (runs of uncontrolled samples): the kill's is the longest (a restart
    # takes at least a process start, >= 0.2 s, while the plant plays <= 20 passive samples/s).
    edges = np.flatnonzero(np.diff(np.r_[1, c.astype(np.int8), 1]))
    runs = list(zip(edges[::2], edges[1::2], strict=True))  # [start, stop) of each passive stretch
    start, stop = max(runs, key=lambda run: run[1] - run[0])
    assert start > 100 and c[:start].all()  # controlled before the kill (the 200 commands)
    assert stop - start >= 4, runs  # passive after it ...
    assert r["command"][~c].max() == 0.0 == r["command"][~c].min()  # ... with u = 0
    assert c[stop:].all() and stop < c.size  # ... and controlled again after the restart, to the end
    assert np.all(np.isfinite(r["floor_abs_accel"]))
