"""Offline campaigns on both cores: the N-ATMD Monte Carlo's simulations in worker processes give
the numbers of one process, in model order, and report their progress."""

from __future__ import annotations

import io

import numpy as np
import pytest
from pcatmd_control.complete_model import PhaseGains
from pcatmd_control.robustness import draw_models
from pcatmd_control.specimen import load_specimen


@pytest.fixture(scope="module")
def three_atmds(repo_root):
    from pcatmd_sim.plant.offline import atmds_noise
    from pcatmd_sim.plant.run_inputs import load_input

    specimen = load_specimen(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    xg = np.asarray(load_input(specimen, "el_centro", 65.0).accel, dtype=float)[:600]
    noise = atmds_noise(xg.size, specimen.n_atmds, 0.1 / 3, 0)
    stack = draw_models(specimen, 5, 3)
    gains = {"designed": (PhaseGains(100.0, 1.0),) * 3, "softer": (PhaseGains(50.0, 0.8),) * 3}
    # Model 1 counted unstable for one gain set: its row is skipped there, kept for the other.
    stable = {"designed": [True, False, True, True, True], "softer": [True] * 5}
    return specimen, gains, list(stack.perturbations), stable, xg, noise


def test_monte_carlo_simulations_on_two_processes_equal_one_in_model_order(three_atmds):
    from pcatmd_control.progress import reporting
    from pcatmd_sim.plant.robustness_check import atmds_model_responses

    one = atmds_model_responses(*three_atmds, workers=1)
    out = io.StringIO()
    with reporting("pcatmd design", out, first_after_s=0.0, every_s=0.0):
        two = atmds_model_responses(*three_atmds, workers=2)
    assert [len(one[k]["RL1"]) for k in ("designed", "softer")] == [4, 5]
    for name in one:
        for key in ("RL1", "RL2", "worst_floor_RL1"):
            assert two[name][key] == pytest.approx(one[name][key], rel=1e-9, abs=1e-9)
    # The models differ (else the order would not be tested).
    assert len(set(np.round(one["softer"]["RL2"], 6))) > 1
    lines = [ln for ln in out.getvalue().splitlines() if "Monte Carlo (simulations)" in ln]
    assert len(lines) == 5  # one per chunk: four per worker, at most one per model
    assert lines[-1].startswith("pcatmd design: Monte Carlo (simulations): model 5")
