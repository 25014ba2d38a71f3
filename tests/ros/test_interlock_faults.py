"""The interlock under load and the interlock rows of the fault table.

Proof under load: the real-time experiment (2.5 s of El Centro at 65 gal) three times, each beside
2× as many busy loops as cores, started and stopped by the test. Each run either stays within the
limits (exit 0, no trip) or trips the interlock within 20 samples (0.1 s) of the first stroke at
the interlock level and exits 4; never a stroke, motor force or command beyond the specimen's
limits in the bag. What is counted is read from the bags; nothing is timed.

The fault rows (pcatmd_sim.experiment.interlock_faults) run once for the module through
``pcatmd faults --only``; each is pinned by a test of what must hold whatever the load.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_sim.experiment.interlock_faults import ROWS, bag_summary, busy_loops
from pcatmd_sim.plant.failures import RUN_FAILED_EXIT

REPO = Path(__file__).resolve().parents[2]
LIMITS = load_specimen(default_config_path()).limits


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = [str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim")]
    env["PYTHONPATH"] = os.pathsep.join([*src, *filter(None, [env.get("PYTHONPATH")])])
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


# The default run makes one attempt; CI (marker `full`) three. Each is about 100 s with busy
# loops on every core, which slow the other worker's tests as much as this one.
@pytest.mark.parametrize("attempt", [1, pytest.param(2, marks=pytest.mark.full),
                                     pytest.param(3, marks=pytest.mark.full)])
def test_realtime_run_beside_busy_loops_stays_within_limits_or_trips_and_fails(tmp_path, attempt):
    out = tmp_path / "bags"
    with busy_loops(2 * (os.cpu_count() or 1), seconds=400):
        p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
                            "--pga-gal", "65", "--duration", "2.5", "--clock", "realtime", "--no-preflight",
                            "--out", str(out)],
                           cwd=REPO, env=_env(), capture_output=True, text=True, timeout=400)
    assert p.returncode in (0, RUN_FAILED_EXIT), p.stderr[-3000:]
    b = bag_summary(out / "pca_atmd", LIMITS)
    assert b["within_limits"] and b["finite"], b
    failed = [ln for ln in p.stderr.splitlines() if ln.startswith("run failed:")]
    if p.returncode == 0:
        assert not b["trips"] and not failed
    else:
        assert failed and b["failures"]
        if b["first_at_level_k"] is not None:
            assert b["trip_k"] is not None and b["trip_k"] - b["first_at_level_k"] <= 20, b


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> dict[str, dict]:
    # The five rows are one `pcatmd faults` run: five 3 s runs of the node set, two of them in
    # real time (about 45 s on a quiet 2-core machine).
    out = tmp_path_factory.mktemp("interlock_faults") / "runs"
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", "faults", "--json", "--only", ",".join(ROWS),
                        "--out", str(out)], cwd=REPO, env=_env(), capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    got = {r["key"]: r for r in json.loads(p.stdout)}
    assert list(got) == list(ROWS)
    return got


@pytest.mark.full
def test_every_interlock_row_keeps_the_bag_within_the_limits(rows):
    for key, r in rows.items():
        assert r["bag"] == "within limits" and r["details"]["finite"], key


@pytest.mark.full
def test_cpu_overload_stays_within_limits_or_trips(rows):
    d = rows["cpu_overload"]["details"]
    assert d["within_limits"]
    if d["first_at_level_k"] is not None:
        assert d["trip_k"] is not None and d["trip_k"] - d["first_at_level_k"] <= 20
    if d["trips"]:
        # "time to detect" is the trip's time in the run (its stamp), the time the failure line
        # names -- in real time not trip_k · dt (sample 0 is re-sent until the loop answers).
        assert rows["cpu_overload"]["detected_s"] == d["trip_t_s"]
        assert any(f"interlock tripped at t={d['trip_t_s']:.3f} s" in f for f in d["failures"]), d


def test_a_bar_in_an_interlock_reason_does_not_split_the_markdown_cell():
    from pcatmd_sim.experiment.faults import FaultRow, format_table

    row = FaultRow("stroke_interlock", "stroke", 2.46, "interlock", "|stroke| 19.86 cm", 0, None,
                   "within limits")
    line = format_table([row]).splitlines()[2]
    assert line == "| stroke | 2.46 s | interlock | \\|stroke\\| 19.86 cm | 0 | — | within limits |"


@pytest.mark.full
@pytest.mark.parametrize("key", ["command_delay_1", "command_delay_2"])
def test_command_delay_either_stays_stable_or_the_interlock_catches_it(rows, key):
    # Whether the default gains tolerate the delay is the design's business (its delay margin);
    # what must hold is that a loop the delay destabilises is caught by the interlock (the clamp
    # holds the command at the motor's limit, the divergence or stroke interlock trips), never
    # left to run beyond the limits.
    d = rows[key]["details"]
    assert d["within_limits"]
    if d["failures"]:
        assert d["trips"] and d["trips"][0]["kind"] in ("divergence", "stroke"), d


@pytest.mark.full
def test_stroke_at_the_interlock_trips_within_20_samples_and_the_end_stop_holds(rows):
    d = rows["stroke_interlock"]["details"]
    assert d["trips"] and d["trips"][0]["kind"] == "stroke"
    assert d["trip_k"] is not None and d["trip_k"] - d["first_at_level_k"] <= 20
    assert d["peak_stroke_m"] <= LIMITS.stroke_m * (1 + 1e-9)


@pytest.mark.full
def test_a_nan_inf_command_flood_is_never_applied(rows):
    d = rows["command_flood_nan"]["details"]
    assert d["nonfinite_commands"] > 0 and d["finite"] and d["within_limits"]


@pytest.mark.full
def test_the_lockstep_trip_equals_the_offline_simulator(rows):
    # The same interlock objects in the node and offline: the lock-step run that tripped is the
    # offline run with the interlock and end stops, sample for sample.
    import numpy as np
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.offline import simulate
    from pcatmd_sim.plant.run_inputs import resolve_gains
    from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD, accelerometer_noise
    from pcatmd_sim.plant.table5 import interlock_settings

    spec = load_specimen(default_config_path())
    run = load_run(rows["stroke_interlock"]["details"]["bag_path"])
    n = len(run.response.t)
    xg = load_record("el_centro", pga_gal=200.0, dt=spec.dt).accel[:n]
    (gains,), _ = resolve_gains(spec, None)
    off = simulate(spec, xg, "pca_atmd", gains, noise=accelerometer_noise(n, DEFAULT_NOISE_STD, 0),
                   interlock=interlock_settings(spec), end_stop_m=spec.limits.stroke_m)
    assert off.interlock[0]["trip_k"] == rows["stroke_interlock"]["details"]["trip_k"]
    np.testing.assert_allclose(run.response.stroke, off.stroke, rtol=1e-9, atol=1e-12)
