"""``pcatmd baselines``: the passive baselines tuned as well as the method, beside the configured one."""

from __future__ import annotations

import json

import pytest
from conftest import run_pcatmd
from helpers.paths import REPO


@pytest.fixture(scope="module")
def report() -> dict:
    rc, out, err = run_pcatmd("baselines", "--record", "el_centro", "--json")
    assert rc == 0, err
    return json.loads(out)


@pytest.fixture
def rows(report: dict) -> dict:
    return {r["variant"]: r for r in report["rows"]}


PASSIVE = {"configured", "warburton", "h2_optimal", "md_only"}


def test_the_h2_optimum_is_the_lowest_cost_of_the_same_device(rows: dict) -> None:
    assert set(rows) >= PASSIVE
    assert rows["h2_optimal"]["h2_cost"] < min(rows["configured"]["h2_cost"], rows["warburton"]["h2_cost"])


def test_the_slider_only_tmd_drops_the_rotating_inertia_and_keeps_the_slider(rows: dict) -> None:
    same, md = rows["h2_optimal"]["devices"][0], rows["md_only"]["devices"][0]
    assert md["inertial_mass_kg"] == 0.0 and same["inertial_mass_kg"] > 0.0
    assert md["slider_mass_kg"] == same["slider_mass_kg"]


def test_the_optimally_tuned_device_reduces_the_roof_more_than_the_configured_tuning(rows: dict) -> None:
    # Table 2's ζ = 0.2 is over-damped for the absorbing mass: the H2 optimum is lightly damped.
    rl2 = {k: r["records"]["el_centro"]["roof_rl2_pct"] for k, r in rows.items()}
    assert rl2["h2_optimal"] > rl2["configured"]
    zeta = {k: rows[k]["devices"][0]["damping_ratio"] for k in PASSIVE}
    assert zeta["h2_optimal"] < zeta["configured"]


def test_the_lqr_baselines_need_the_pca_atmds_effort(rows: dict, report: dict) -> None:
    # Equal effort, not equal H2: the peak motor force (u + kd·s + cd·ṡ) of the one, the RMS of u
    # of the other, over the same records, within the search's 0.1 %.
    pca = rows["pca_atmd"]["records"]["el_centro"]
    peak = rows["lqr_equal_peak"]["records"]["el_centro"]["peak_device_force_n"]
    assert peak == pytest.approx(pca["peak_device_force_n"], rel=2e-3)
    assert "q_scale" in rows["lqr_equal_rms"]["setting"] and "lqr_h2_matched" in rows
    pairs = {(p["better"], p["than"]) for p in report["paired"]}
    assert ("pca_atmd", "lqr_equal_peak") in pairs


def test_the_local_sensor_feedback_needs_the_pca_atmds_effort_and_is_paired_with_it(rows: dict, report: dict
                                                                                     ) -> None:
    pca = rows["pca_atmd"]["records"]["el_centro"]
    sof = rows["sof_equal_peak"]
    assert sof["records"]["el_centro"]["peak_device_force_n"] == pytest.approx(pca["peak_device_force_n"],
                                                                               rel=2e-3)
    assert len(sof["local_gains"]) == 1 and len(sof["local_gains"][0]) == 3  # one unit, its 3 sensors
    assert "sof_equal_rms" in rows
    against = {p["than"] for p in report["paired"] if p["better"] == "pca_atmd"}
    assert against == set(rows) - {"pca_atmd"}  # the PCA-ATMD against every baseline


def test_every_figure_carries_its_median_and_lognormal_dispersion(rows: dict) -> None:
    import math

    s = rows["h2_optimal"]["stats"]
    rl2 = rows["h2_optimal"]["records"]["el_centro"]["roof_rl2_pct"]
    assert s["roof_rl2_pct"]["median"] == pytest.approx(rl2)
    assert s["roof_rl2_pct"]["beta"] is None  # one record: no dispersion
    import numpy as np
    from pcatmd_sim.plant.passive_baselines import dispersion

    # β of a reduction is that of the response ratio 1 - RL/100 (FEMA P695: std of ln).
    assert dispersion("roof_rl2_pct", np.array([0.0, 50.0])) == pytest.approx(
        np.std([0.0, math.log(0.5)], ddof=1))
    assert dispersion("peak_stroke_m", np.array([0.1, 0.4])) == pytest.approx(
        np.std([math.log(0.1), math.log(0.4)], ddof=1))


def test_passive_only_skips_the_active_rows() -> None:
    rc, out, _ = run_pcatmd("baselines", "--record", "kobe", "--passive-only", "--json")
    assert rc == 0 and {r["variant"] for r in json.loads(out)["rows"]} == PASSIVE


def test_the_table_names_every_baseline_and_the_records() -> None:
    rc, out, _ = run_pcatmd("baselines", "--config", str(REPO / "config" / "sadek_10storey_2atmd.yaml"),
                            "--record", "kobe", "--passive-only")
    assert rc == 0
    assert "slider mass md only, H2-optimal" in out and "same device, configured tuning" in out
    # header + 4 baselines + the two H2 optima within the config's stroke limit
    assert sum(line.startswith("| ") for line in out.splitlines()) == 7
    assert "1 record(s): kobe" in out


@pytest.mark.parametrize("argv, names", [
    (("--record", "nope"), "unknown record 'nope'"),
    (("--record", "all", "--pga-gal", "100"), "--pga-gal"),
    (("--record", "kobe", "--pga-gal", "-1"), "--pga-gal"),
    (("--config", "/nonexistent.yaml"), "nonexistent.yaml"),
])
def test_bad_input_is_one_line_naming_it(argv: tuple[str, ...], names: str) -> None:
    rc, _out, err = run_pcatmd("baselines", *argv)
    assert rc == 2 and names in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.full
def test_a_suite_run_covers_every_component_and_says_whether_differences_beat_the_scatter() -> None:
    rc, out, err = run_pcatmd("baselines", "--config", str(REPO / "config" / "sadek_10storey.yaml"),
                              "--suite", "farfield", "--sa-g", "0.3", "--passive-only", "--json")
    # At this level the passive optima without the stroke limit stroke beyond it: a failed run.
    assert rc in (0, 4) and (rc == 4) == ("run failed" in err), err[-2000:]
    got = json.loads(out)
    assert all(len(r["records"]) == 44 for r in got["rows"])  # FEMA P695 far-field: 22 records × 2
    pairs = {(p["better"], p["than"]): p for p in got["paired"]}
    p = pairs[("h2_optimal", "configured")]
    assert p["records"] == 44 and 0.0 <= p["wilcoxon_p"] <= 1.0
    per = got["rows"][0]["records"]
    assert p["records_better"] == sum(
        got["rows"][2]["records"][n]["roof_rl2_pct"] > per[n]["roof_rl2_pct"] for n in per)


@pytest.mark.parametrize("argv", [("--suite", "farfield"), ("--sa-g", "0.3"),
                                  ("--suite", "farfield", "--sa-g", "0"),
                                  ("--suite", "farfield", "--sa-g", "nan")])
def test_a_suite_needs_a_stated_positive_design_level(argv: tuple[str, ...]) -> None:
    rc, _out, err = run_pcatmd("baselines", *argv)
    assert rc == 2 and ("--sa-g" in err) and len(err.strip().splitlines()) == 1


def test_tradeoff_writes_every_family_and_its_reference_point_is_the_table_row(tmp_path) -> None:
    import csv

    rc, out, err = run_pcatmd("baselines", "--record", "el_centro", "--json",
                              "--tradeoff", str(tmp_path / "t"))
    assert rc == 0, err
    rows = {r["variant"]: r for r in json.loads(out)["rows"]}
    with open(tmp_path / "t" / "tradeoff.csv") as f:
        pts = list(csv.DictReader(f))
    fams = {p["family"] for p in pts}
    assert fams == {"passive TMD (same device)", "PCA-ATMD", "LQR full state", "local-sensor output feedback"}
    designed = next(p for p in pts if p["family"] == "PCA-ATMD" and float(p["value"]) == 1.0)
    assert float(designed["roof_rl2_pct"]) == pytest.approx(
        rows["pca_atmd"]["records"]["el_centro"]["roof_rl2_pct"], rel=1e-9)
    # More weight on the structure, more force: the LQR curve is ordered by its effort.
    lqr = sorted((float(p["value"]), float(p["peak_motor_force_n"]))
                 for p in pts if p["family"] == "LQR full state")
    assert [f for _, f in lqr] == sorted(f for _, f in lqr)
    png = (tmp_path / "t" / "tradeoff.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_tradeoff_with_passive_only_or_into_a_file_is_refused(tmp_path) -> None:
    (tmp_path / "f").write_text("x")
    for argv in (("--passive-only", "--tradeoff", str(tmp_path / "d")), ("--tradeoff", str(tmp_path / "f"))):
        rc, _out, err = run_pcatmd("baselines", "--record", "kobe", *argv)
        assert rc == 2 and "--tradeoff" in err and len(err.strip().splitlines()) == 1


def test_a_run_over_the_configs_limits_is_marked_and_exits_non_zero() -> None:
    # The 10-storey config's design limits (stroke, the motor's whole force u + kd·s + cd·ṡ, the
    # command): a row is marked exactly when one of its hwa048 peaks is beyond one, and the
    # command then fails (exit 4, one "run failed" line each).
    from pcatmd_control.config.specimen import load_specimen

    config = REPO / "config" / "sadek_10storey.yaml"
    lim = load_specimen(config).design.response_limits
    rc, out, err = run_pcatmd("baselines", "--config", str(config), "--record", "hwa048", "--json")
    rows = {r["variant"]: r for r in json.loads(out)["rows"]}
    over = {k for k, r in rows.items() if r["exceeds"]}
    assert rc == (4 if over or "run failed" in err else 0)
    assert bool(over) <= ("run failed" in err)
    for k, r in rows.items():
        p = r["records"]["hwa048"]
        active = p["peak_command_n"] > 0
        beyond = (p["peak_stroke_m"] > lim.stroke_peak_m
                  or (active and lim.motor_force_peak_n is not None
                      and p["peak_device_force_n"] > lim.motor_force_peak_n)
                  or (active and lim.force_peak_n is not None and p["peak_command_n"] > lim.force_peak_n))
        assert (k in over) == beyond
    assert {"h2_optimal_limited", "md_only_limited"} <= set(rows)


def test_ctrl_c_stops_a_run_on_two_processes_with_one_line_and_exit_130(tmp_path) -> None:
    """A real SIGINT to `baselines --record all` on the 10-storey building once its workers run:
    exit 130, one "interrupted" line and no traceback, and every worker process ended (counted
    by PID)."""
    import os
    import sys

    from helpers.procs import interrupted_command

    gains = tmp_path / "gains.yaml"
    gains.write_text("gains: {Ga: 10.0, ga: 1.0}\n")  # small stable gains: no design in the way
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PCATMD_WORKERS": "2"}
    workers: list[int] = []

    def workers_running(proc, _err_lines: list[str]) -> None:
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
            workers.extend(int(p) for p in f.read().split())
        assert len(workers) == 2  # the pool lives until the last active row: still running

    rc, err_lines = interrupted_command(
        [sys.executable, "-m", "pcatmd_sim.cli", "baselines", "--config",
         str(REPO / "config" / "sadek_10storey.yaml"), "--record", "all", "--gains", str(gains)],
        env, REPO, lambda ln: ln.startswith("pcatmd baselines: 7 records on 2 processes"), 600,
        workers_running)
    assert rc == 130
    assert err_lines[-1] == "pcatmd baselines: interrupted"
    assert sum("interrupted" in ln for ln in err_lines) == 1
    assert not any("Traceback" in ln for ln in err_lines)
    for pid in workers:  # killed and reaped by the parent before it exited
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
