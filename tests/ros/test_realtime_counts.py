"""A real-time run's timing counts, each named for what it counts, and the plant's equal to what
the bag analysis finds: a user is never told "deadline misses 0" of a run whose bag has gaps
without being told what the gaps are.

* deadline misses: commands not back by the plant's next tick (none in an uncontrolled run);
* skipped periods: Δt slots the plant's tick left without a sample (it came late), counted by the
  plant from its own stamps and by ``pcatmd analyze`` from the bag's, with one function
  (:func:`pcatmd_control.graph.stamps.periods_without_a_sample`);
* samples missing from the bag: played but not recorded (their own line, ``report_bag_shortfall``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.ros import probe_node
from helpers.wait import stall, wait_until
from pcatmd_control.graph.stamps import periods_without_a_sample
from pcatmd_sim.cli.experiment import timing_counts

DT = 0.005


def test_periods_without_a_sample_count_the_empty_slots_of_a_gap():
    ns = round(DT * 1e9)
    assert periods_without_a_sample(ns, DT) == 0  # on time
    assert periods_without_a_sample(round(1.4 * ns), DT) == 0  # late, but inside its own slot
    assert periods_without_a_sample(round(1.6 * ns), DT) == 1
    assert periods_without_a_sample(41 * ns, DT) == 40  # a 0.2 s stall
    assert periods_without_a_sample(round(0.2 * ns), DT) == 0  # a catch-up tick right after a late one


def test_the_real_time_line_names_each_count_and_lock_step_keeps_its_own():
    rt = timing_counts({"deadline_misses": 0, "skipped_periods": 62, "case": "uncontrolled"}, "realtime")
    assert rt == ("deadline misses 0 (no commands in this case), skipped periods 62 (Δt slots without "
                  "a sample: the plant's tick came late)")
    pca = timing_counts({"deadline_misses": 3, "skipped_periods": 0, "case": "pca_atmd"}, "realtime")
    assert pca.startswith("deadline misses 3 (commands not back by the next tick), skipped periods 0")
    assert timing_counts({"deadline_misses": 0, "case": "pca_atmd"}, "lockstep") == "deadline misses 0"


def _bag(path, clock: str, **kw):
    from pcatmd_control.config.specimen import default_config_path, load_specimen
    from pcatmd_control.model.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.plant.offline import simulate

    from pcatmd_msgs_json import run_metadata

    spec = load_specimen(default_config_path())
    xg = 0.5 * np.sin(2 * np.pi * 1.43 * np.arange(400) * DT)
    md = run_metadata(run_id=f"rt-{clock}", specimen_name=spec.name, specimen_parameters={},
                      record_key="x", substitute_for=None, provenance=None, pga_gal=50.0, case="uncontrolled",
                      gains=None, filter_sos=None, clock=clock, actuator="force", noise=None, dt_s=DT)
    return write_response_bag(path, simulate(spec, xg, "uncontrolled", PAPER_GAINS), md, **kw)


def test_analysis_names_the_gaps_of_each_clock(tmp_path):
    from pcatmd_sim.bags.analysis import load_run

    k = np.arange(400)
    late = np.round((k + 40 * (k >= 200)) * DT * 1e9).astype(np.int64)  # one tick 0.2 s late
    # Real time, a tick 0.2 s late, every sample in the bag: skipped periods, nothing lost.
    text = " | ".join(load_run(_bag(tmp_path / "rt", "realtime", stamps_ns=late, run_finished_details={
        "samples": 400, "skipped_periods": 40})).warnings)
    assert ("40 skipped periods in the real-time stamps (Δt slots without a sample, in 1 gap: where the "
            "plant's tick came late, it played the sample late, not lost; the plant counted 40; every "
            "sample played is in the bag)") in text
    assert "missing" not in text
    # Real time, 40 samples lost by the bag: the slots are said, and the shortfall beside them.
    text = " | ".join(load_run(_bag(tmp_path / "rt_lost", "realtime", skip=range(200, 240),
                                    run_finished_details={"samples": 400, "skipped_periods": 0})).warnings)
    assert "the plant counted 0; the others are samples missing from the bag" in text
    assert "the bag holds 360 of the 400 samples the plant played (40 missing" in text
    # Lock-step (stamps k·Δt): a gap is a sample missing from the bag.
    text = " | ".join(load_run(_bag(tmp_path / "ls", "lockstep", skip=range(200, 240))).warnings)
    assert "40 samples missing (gaps in the k·Δt stamps)" in text and "skipped periods" not in text


@pytest.mark.ros
def test_a_real_time_plant_stopped_mid_run_counts_the_skipped_periods_the_bag_analysis_finds(tmp_path):
    """The plant SIGSTOPped for 0.3 s in the middle of a real-time uncontrolled run: no command is
    due (deadline misses 0), its tick comes late once, and the skipped periods it reports are the
    ones ``pcatmd analyze`` finds in the bag's stamps."""
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.experiment.processes import RUN_MARKER_ENV, marked_processes
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    ns = f"/rtc_{uuid.uuid4().hex[:8]}"
    marker = f"rtc-{uuid.uuid4().hex[:8]}"
    out = tmp_path / "bags"
    env = sources_first_on_pythonpath(dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                                           **{RUN_MARKER_ENV: marker}))
    with probe_node("rtc") as (node, ex):
        seen: list[int] = []
        node.create_subscription(JointState, f"{ns}/structure/response", lambda m: seen.append(1),
                                 qos_profile_sensor_data)
        proc = subprocess.Popen(
            [sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro", "--pga-gal", "65",
             "--cases", "uncontrolled", "--clock", "realtime", "--no-preflight", "--duration", "3",
             "--launch", "modules", "--json", "--namespace", ns, "--out", str(out)],
            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        try:
            wait_until(lambda: len(seen) >= 100, 180, "the plant playing samples", alive=[proc],
                       tick=lambda: ex.spin_once(timeout_sec=0.05))
            plant = next(pid for pid in marked_processes(marker)
                         if b"plant_node" in Path(f"/proc/{pid}/cmdline").read_bytes())
            os.kill(plant, signal.SIGSTOP)
            try:
                stall(0.3, "the plant stopped: its next tick comes 0.3 s late")
            finally:
                os.kill(plant, signal.SIGCONT)
            stdout, stderr = proc.communicate(timeout=180)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert proc.returncode == 0, stderr[-2000:]
    meta = json.loads(stdout)[0]["runs"]["uncontrolled"]
    assert meta["deadline_misses"] == 0
    assert meta["skipped_periods"] >= 0.3 / DT * 0.8  # the stall, at least
    line = next(ln for ln in stderr.splitlines() if ln.startswith("  uncontrolled: "))
    assert f"skipped periods {meta['skipped_periods']} (Δt slots without a sample" in line
    warnings = load_run(out / "uncontrolled").warnings
    warn = next(w for w in warnings if "skipped periods in the real-time stamps" in w)
    assert warn.split(": ", 1)[1].startswith(f"{meta['skipped_periods']} skipped periods"), warn
    assert f"the plant counted {meta['skipped_periods']}; every sample played is in the bag" in warn
