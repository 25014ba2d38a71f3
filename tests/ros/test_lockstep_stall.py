"""Lock-step is deterministic whatever the wall clock does: a controller (or filter) that stalls
(SIGSTOP, for longer than ``command_timeout_s``) is waited for, and the run still equals the
offline simulator with no passive sample; only a controller that is gone (its command writer's
liveliness lost) puts its ATMD on the passive TMD (tests/ros/test_graph.py's kill test,
tests/ros/test_multi_nodes.py's kill-one-controller). Every wait is on an event with a deadline."""

from __future__ import annotations

import os
import signal
import uuid

import numpy as np
from helpers.paths import sources_first_on_pythonpath
from helpers.wait import stall

sources_first_on_pythonpath()

from pcatmd_control.model.complete_model import PAPER_GAINS  # noqa: E402
from pcatmd_control.nodes.qos import COMMAND_LIVELINESS_S  # noqa: E402
from pcatmd_sim.experiment import processes  # noqa: E402
from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, load_result, wait_for_exit, wait_list  # noqa: E402
from pcatmd_sim.experiment.probe import GraphProbe  # noqa: E402
from pcatmd_sim.plant import offline  # noqa: E402

#: The controller's stall: more than twice the default command_timeout_s (0.2 s), well within the
#: liveliness lease (1 s from its last command; a loaded machine may add to the stop).
CONTROLLER_STOP_S = 0.45
#: The filter's stall: longer than the lease too (the plant tracks the command writer, not the filter).
FILTER_STOP_S = 1.5


def _stop_for(pid: int, seconds: float) -> None:
    processes.signal_group(pid, signal.SIGSTOP)
    try:
        stall(seconds, "the node's stall")
    finally:
        processes.signal_group(pid, signal.SIGCONT)


def test_a_stalled_controller_and_filter_are_waited_for_and_the_run_equals_offline(paper_config, specimen,
                                                                                  tmp_path):
    """SIGSTOP the controller 0.45 s, later the filter 1.5 s, mid-run (each > command_timeout_s =
    0.2 s): 0 passive samples, every sample controlled, the figures of the offline simulator to
    1e-9, and the plant says it waited (``late_command_waits``, ``longest_command_wait_s``)."""
    from pcatmd_sim.ground_motions import load_record

    assert CONTROLLER_STOP_S < COMMAND_LIVELINESS_S < FILTER_STOP_S
    record = load_record("el_centro", pga_gal=65, dt=specimen.dt).accel[:3000]
    np.save(tmp_path / "rec.npy", record)
    ns = f"/pcatmd_stall_{uuid.uuid4().hex[:8]}"
    probe = GraphProbe.counting(f"{ns}/atmd/force_command")
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        filt = la.start(NodeSpec("pcatmd_control", "filter_node", {"use_sim_time": True}))
        ctrl = la.start(NodeSpec("pcatmd_control", "phase_controller_node", {"use_sim_time": True}))
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "record_file": str(tmp_path / "rec.npy"), "result_file": str(tmp_path / "res.npz"),
            "use_sim_time": True, "command_timeout_s": 0.2,
            "wait_subscribers": [*wait_list("pca_atmd", "force", False, 3), "atmd/force_command:2"]}))
        alive = lambda: plant.poll() is None  # noqa: E731
        assert probe.wait_for(200, 60, alive), f"200 commands: plant log {la.log_tail('plant_node')}"
        _stop_for(ctrl.pid, CONTROLLER_STOP_S)
        assert probe.wait_for(probe.count + 200, 60, alive), "200 more commands after SIGCONT"
        _stop_for(filt.pid, FILTER_STOP_S)
        assert wait_for_exit(plant, 120) == 0, la.log_tail("plant_node")
    finally:
        codes = la.stop_all()
        probe.close()
    assert all(c is not None for c in codes.values())
    r = load_result(tmp_path / "res.npz")
    meta = r["meta"]
    print(f"waits: {meta.get('late_command_waits')} late commands waited for, longest "
          f"{meta.get('longest_command_wait_s')} s; passive samples {meta['passive_fallback_samples']}")
    assert meta["passive_fallback_samples"] == 0 and meta["fallback_events"] == 0 and r["controlled"].all()
    # Both stalls were seen and waited out (the wait covers the stop, less what the loop had queued).
    assert meta["late_command_waits"] >= 2
    assert meta["longest_command_wait_s"] >= FILTER_STOP_S - 0.3
    ref = offline.simulate(specimen, record, "pca_atmd", PAPER_GAINS)
    for got, want in ((r["floor_abs_accel"][:, -1], ref.roof_abs_accel), (r["stroke"], ref.stroke[:, 0]),
                      (r["command"], ref.force[:, 0])):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))


def test_a_liveliness_lease_no_controller_offers_is_refused_in_one_line(paper_config):
    """command_liveliness_s shorter than the controllers' lease would match none of them: exit 2."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "pcatmd_sim.nodes.plant_node", "--ros-args", "--params-file",
                        str(paper_config), "-p", "record:=el_centro", "-p", "command_liveliness_s:=0.5",
                        "-r", f"__ns:=/pcatmd_stall_{uuid.uuid4().hex[:8]}"],
                       capture_output=True, text=True, timeout=60, env=dict(os.environ))
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: command_liveliness_s: 0.5 would match no pcatmd controller (they offer 1 s): give 0 or at "
        "least that"]
