"""`pcatmd benchmark PART --quick --json`: every part runs and its JSON is complete and self-describing.

No speed is asserted (speed is measured in benchmarks, never in tests): only that every figure is a
min / median / max of >= 3 repeats beside a same-run baseline, with a finite, positive ratio, and
that the machine's load is recorded.
"""

from __future__ import annotations

import json
import math

import pytest
from pcatmd_sim.cli import main


def _run(capfd, part: str, *extra: str) -> dict:
    assert main(["benchmark", part, "--quick", "--json", *extra]) == 0
    out = json.loads(capfd.readouterr().out)
    assert set(out) >= {"about", "machine", part}
    assert len(out["machine"]["loadavg_1_5_15"]) == 3
    # which machine measured it: figures of two machines are never one comparison
    assert out["machine"]["cpu_model"] and out["machine"]["kernel"] and out["machine"]["virtualisation"]
    return out[part]


def _comparisons(node: object, path: str = "") -> list[tuple[str, dict]]:
    """Every figure-beside-baseline object in the JSON (they carry ``ratio`` and ``baseline``)."""
    found = []
    if isinstance(node, dict):
        if "ratio" in node and "baseline" in node:
            found.append((path, node))
        for k, v in node.items():
            found += _comparisons(v, f"{path}.{k}")
    return found


def _check_comparisons(part: dict, at_least: int) -> list[str]:
    comps = _comparisons(part)
    assert len(comps) >= at_least
    for path, c in comps:
        assert math.isfinite(c["ratio"]) and c["ratio"] > 0, path
        assert isinstance(c["higher_is_better"], bool), path
        for side in ("figure", "baseline"):
            s = c[side]
            assert s["n"] >= 3 and len(s["values"]) == s["n"], (path, side)
            assert s["min"] <= s["median"] <= s["max"], (path, side)
            assert math.isfinite(s["median"]) and s["median"] >= 0, (path, side)
        assert c["what"] and c["baseline_is"], path
    for key in ("machine_before", "machine_after"):
        assert len(part[key]["loadavg_1_5_15"]) == 3
    return [p for p, _ in comps]


def test_offline_benchmark_json_has_every_baseline(capfd) -> None:
    part = _run(capfd, "offline")
    paths = _check_comparisons(part, at_least=6)
    for key in ("numpy_loop", "modal_lfilter", "dlsim"):
        assert f".simulation.{key}" in paths
        # The baselines run the same closed loops: their outputs agree with ours.
        assert part["simulation"][key]["max_rel_output_diff"] < 1e-6
    assert {".simulate_record_all", ".simulate_record_all_cold_cache", ".full_vs_dlsim"} <= set(paths)
    # threadpoolctl is a pinned requirement: the BLAS-thread comparison always runs.
    blas = part["blas_threads"]
    assert blas["available"], blas
    assert set(blas["sizes"]) == {"16", "64"}
    assert blas["setting_BLAS_ONE_THREAD_MAX_STATES"] > 0


def test_bags_benchmark_json_has_every_baseline(capfd) -> None:
    part = _run(capfd, "bags")
    paths = _check_comparisons(part, at_least=6)
    assert {".write_mcap", ".write_sqlite3", ".read_raw_mcap", ".decode"} <= set(paths)


@pytest.mark.ros
@pytest.mark.slow
def test_ros_benchmark_json_has_every_shape_beside_the_bare_chain(capfd) -> None:
    # The smallest run that takes every code path: --quick (each shape's graph started once per
    # side, its repeats consecutive parts of that run), real-time runs of the shortest length the
    # command accepts.
    part = _run(capfd, "ros", "--realtime-seconds", "0.5")
    assert part["quick"] and part["repeats_are"] == "consecutive parts of one run"
    _check_comparisons(part, at_least=24)
    for shape in ("process_per_node", "process_per_node_no_recorder", "process_per_atmd", "composed",
                  "composed_no_recorder"):
        assert part["lockstep"][shape]["throughput"]["figure"]["n"] >= 3
    assert set(part["lockstep"]["process_per_node"]["peak_rss"]) == {
        "plant_node", "filter_node", "phase_controller_node", "bag_recorder_node"}
    for shape in ("process_per_node", "process_per_atmd", "composed"):
        rt = part["realtime"][shape]
        assert {"latency_p50", "latency_p99", "deadline_misses"} <= set(rt)
        misses = rt["deadline_misses"]
        # totals are the per-run counts added up, each run at most one miss per sample
        for side, total in (("figure", "figure_total"), ("baseline", "baseline_total")):
            assert misses[total] == sum(misses[side]["values"]), (shape, side)
            assert all(0 <= v <= misses["samples_per_run"] for v in misses[side]["values"]), (shape, side)
    # --quick: each shape's pre-flight verdict from its lock-step run's round trips (the samples
    # after the warm-up of one run of 3 x 200 steps), beside its real-time misses.
    cal = part["preflight_calibration"]
    assert set(cal) == {"process_per_node", "process_per_atmd", "composed"}
    for key, c in cal.items():
        assert isinstance(c["preflight"]["ok"], bool) and 0 < c["preflight"]["samples"] <= 600, key
        assert c["realtime_samples_total"] == 3 * part["realtime"][key]["samples_per_run"], key
    nodes = part["startup"]["nodes"]
    assert set(nodes) == {"plant_node", "filter_node", "phase_controller_node", "velocity_predictor_node",
                          "bag_recorder_node", "plant_node_named_record"}
    for name, entry in nodes.items():
        assert {"spawn_to_first_match", "after_interpreter", "cpu_until_matched", "peak_rss"} <= set(entry)
        # The import-only figure is per module: a variant (the plant given a named record) has none.
        assert ("import_only" in entry) == (name != "plant_node_named_record")
    targets = part["targets"]
    assert isinstance(targets["lockstep_process_per_node_ratio_ge_1"]["met"], bool)
    assert isinstance(targets["realtime_process_per_node_misses_le_bare"]["met"], bool)
    composed = targets["lockstep_composed_ge_1_3_x_before"]
    assert composed["required_ratio"] == pytest.approx(1.3 * 0.91)
    assert math.isfinite(composed["ratio_to_bare_process_chain"]) and isinstance(composed["met"], bool)


def test_delay_benchmark_json_has_rl2_ratios_against_the_design_without_the_delay_margin(capfd) -> None:
    part = _run(capfd, "delay")  # --quick: El Centro only
    sets = ["robust default", "no delay margin (baseline)", "nominal"]
    assert list(part["gains"]) == sets and part["required_delay_samples"] == 2
    (row,) = part["records"]
    assert row["record"] == "el_centro" and row["RL2_ratio"]["no delay margin (baseline)"] == 1.0
    for name in sets:
        assert math.isfinite(row["RL2_ratio"][name]) and row["RL2_ratio"][name] > 0
        assert 0 < row["RL2_pct"][name] < 100
    dm = part["delay_margin"]
    assert dm["robust default"]["samples"] >= 2 > dm["no delay margin (baseline)"]["samples"]
    for key in ("machine_before", "machine_after"):
        assert len(part[key]["loadavg_1_5_15"]) == 3


def test_design_benchmark_json_has_the_scaling_table_designs_and_campaign(capfd, tmp_path) -> None:
    assert main(["benchmark", "design", "--quick", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capfd.readouterr().out)
    part = out["design"]
    rows = part["scaling"]["rows"]
    assert [r["states"] for r in rows] == sorted(r["states"] for r in rows) and rows[0]["states"] >= 16
    assert math.isfinite(part["scaling"]["exponent"]) and math.isfinite(part["scaling"]["baseline_exponent"])
    assert part["plot"] and (tmp_path / "design_scaling.png").stat().st_size > 0
    paths = _check_comparisons(part, 2)  # the design and the campaign (the rows are a list)
    assert any("designs.nominal_30_storey" in p for p in paths)
    for row in rows:
        _check_comparisons({"row": row, "machine_before": part["machine_before"],
                            "machine_after": part["machine_after"]}, 1)
    assert part["campaign"]["workers"] >= 2
    # The baselines' record × family work on every core gives one process's figures.
    assert part["baselines"]["workers"] >= 2 and part["baselines"]["same_figures"] is True
    assert ".baselines" in paths
    # The O(n³) kernels beside each evaluation, with their own exponent; the designs' kernel time
    # is a part of the whole design's.
    for row in rows:
        assert row["kernels"]["median"] > 0 and row["rest"]["min"] >= 0
    assert math.isfinite(part["scaling"]["kernel_exponent"]) and part["scaling"]["why"]
    for row in part["design_scaling"]["rows"]:
        assert 0 < row["kernels_s"] < row["design_s"]
    assert math.isfinite(part["design_scaling"]["exponent"])
