"""Offline campaigns on both cores: the N-ATMD Monte Carlo's simulations in worker processes give
the numbers of one process, in model order, and report their progress."""

from __future__ import annotations

import io

import numpy as np
import pytest
from helpers.procs import interrupted_command
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.design.robustness import draw_models
from pcatmd_control.model.complete_model import PhaseGains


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
    from pcatmd_control.design.progress import reporting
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


def test_ctrl_c_stops_a_campaign_on_two_processes_with_one_line_and_exit_130(repo_root, tmp_path):
    """A real SIGINT to `simulate --record all` on the 30-storey frame once its workers run: exit
    130, one "interrupted" line and no traceback, and every worker process ended (counted by PID)."""
    import os
    import sys

    gains = tmp_path / "gains.yaml"
    gains.write_text("gains: {Ga: 10.0, ga: 1.0}\n")  # small stable gains: no design in the way
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PCATMD_WORKERS": "2"}
    workers: list[int] = []

    def workers_running(proc, err_lines: list[str]) -> None:
        assert any(ln.startswith("simulate: 7 records on 2 processes") for ln in err_lines)
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
            workers.extend(int(p) for p in f.read().split())
        assert workers  # six records to go: the workers are still running

    rc, err_lines = interrupted_command(
        [sys.executable, "-m", "pcatmd_sim.cli", "simulate", "--config",
         str(repo_root / "config" / "uniform_30storey.yaml"), "--record", "all", "--gains", str(gains)],
        env, repo_root, lambda ln: ln.startswith("simulate [") and " 1/7 " in ln,  # the first record is back
        600, workers_running)
    assert rc == 130
    assert err_lines[-1] == "pcatmd simulate: interrupted"
    assert sum("interrupted" in ln for ln in err_lines) == 1
    assert not any("Traceback" in ln for ln in err_lines)
    for pid in workers:  # killed and reaped by the parent before it exited
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_a_campaign_worker_keeps_one_blas_thread_for_a_large_building(monkeypatch):
    """Two workers of two BLAS threads each on two cores ran slower than one process."""
    import os

    from pcatmd_control.model.blas import blas_controller
    from pcatmd_sim.plant.offline import blas_threads_for
    from pcatmd_sim.plant.workers import ONE_THREAD

    ctl = blas_controller()
    if ctl is None or (os.cpu_count() or 1) < 2:
        pytest.skip("needs threadpoolctl and two CPUs")

    def threads_inside() -> set[int]:
        with blas_threads_for(500):  # far above the one-thread size
            return {lib.num_threads for lib in ctl.select(user_api="blas").lib_controllers}

    monkeypatch.delenv("PCATMD_BLAS_THREADS", raising=False)
    assert max(threads_inside()) >= 2  # a lone process takes every core for a large loop
    monkeypatch.setenv("PCATMD_BLAS_THREADS", ONE_THREAD["PCATMD_BLAS_THREADS"])
    assert threads_inside() == {1}
