"""End to end: the ROS node set (one process per node, recorder included) writes a bag per run, and
the analysis of those bags alone equals both the plant's own time histories and the offline
simulator for the same record, gains and seed (lock-step, force mode)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.bags.analysis import analyze_paths
from pcatmd_sim.experiment.single_run import run_one
from pcatmd_sim.plant.metrics import building_weight, motor_force, record_metrics
from pcatmd_sim.plant.offline import simulate
from pcatmd_sim.plant.run_inputs import load_input
from pcatmd_sim.plant.sensor_noise import accelerometer_noise
from pcatmd_sim.plant.table5 import CASE_KEYS

DURATION_S = 2.0


def test_bags_of_a_lockstep_run_equal_the_plant_and_the_offline_simulation(tmp_path):
    specimen = load_specimen(default_config_path())
    gm = load_input(specimen, "el_centro", 65.0)
    results = {}
    for case in ("uncontrolled", "pca_atmd"):
        results[case] = run_one({
            "record": "el_centro", "pga_gal": 65.0, "case": case, "gains": PAPER_GAINS, "noise_seed": 4,
            "clock": "lockstep", "actuator": "force", "bag_path": str(tmp_path / case), "launch": "modules",
            "duration_s": DURATION_S, "run_dir": str(tmp_path / f"logs_{case}"),
            "experiment_id": "test-bag-experiment"})
    evaluations, problems = analyze_paths([tmp_path])
    assert problems == [] and len(evaluations) == 1
    ev = evaluations[0]
    assert ev.warnings == []
    weight = building_weight(specimen)
    plant = record_metrics({c: r["response"] for c, r in results.items()}, weight)
    n = round(DURATION_S / specimen.dt)
    xg = gm.accel[:n]
    noise = accelerometer_noise(len(gm.accel), 0.1 / 3.0, 4)[:n]
    sims = {c: simulate(specimen, xg, c, PAPER_GAINS, noise=noise) for c in ("uncontrolled", "pca_atmd")}
    # The motor force the bag gives: the force over step k is reported at k+1 (none for the last
    # sample), plus the virtual spring and damper in force mode.
    sims = {c: replace(r, motor_force=np.zeros((n, 1)) if c == "uncontrolled" else motor_force(
        r.stroke[:, 0], r.rel_velocity[:, 0], np.append(r.force[:-1, 0], np.nan), specimen.atmd,
        "force")[:, None])
        for c, r in sims.items()}
    offline = record_metrics(sims, weight)
    for case in ("uncontrolled", "pca_atmd"):
        for key in CASE_KEYS:
            got = getattr(ev.metrics[case], key)
            assert got == pytest.approx(getattr(plant[case], key), rel=1e-12, abs=1e-12), (case, key)
            assert got == pytest.approx(getattr(offline[case], key), rel=1e-9, abs=1e-12), (case, key)
