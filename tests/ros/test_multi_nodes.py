"""Several decentralised ATMDs on the ROS graph (issue 11): one node set per ATMD, each in its own
namespace ``<ns>/atmd_<name>``, one plant simulating the whole 10-storey building.

Pinned here: lock-step per process and composed equal the offline multi simulator to 1e-9
(3 ATMDs, seeded noise), the bags carry each ATMD's topics in its namespace only, ``analyze`` on
them gives the figures of ``simulate --config <multi>`` (multi_metrics), and killing one ATMD's
controller drops that ATMD alone to the passive TMD while the others keep controlling."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO, sources_first_on_pythonpath

sources_first_on_pythonpath()

from pcatmd_control.config.specimen import load_specimen  # noqa: E402  # noqa: E402
from pcatmd_control.model.complete_model import PhaseGains  # noqa: E402  # noqa: E402
from pcatmd_sim.plant.offline import atmds_noise, simulate  # noqa: E402  # noqa: E402
from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD  # noqa: E402

CONFIG = REPO / "config" / "sadek_10storey_3atmd.yaml"
#: The same moderate gains on every ATMD: stable together and each alone on the building (its
#: controller checks that), and every ATMD pushes (the designed gains switch the roof's off).
GAINS = [PhaseGains(2e5, 5.0)] * 3
SEED = 5
# 2.5 s of record: keeps the 10+ processes of a run short (CI time), and the uncontrolled roof peak
# must stand well above the RL reference floor 0.1 m/s² (0.52 m/s² at 500 samples, 0.097 at 400).
N = 500


def _ns() -> str:
    return f"/pcatmd_multi_{uuid.uuid4().hex[:8]}"


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(got) - want)) / max(float(np.max(np.abs(want))), 1e-300))


@pytest.fixture(scope="module")
def ms():
    return load_specimen(CONFIG)


@pytest.fixture(scope="module")
def gm(ms):
    from pcatmd_sim.plant.run_inputs import load_input

    return load_input(ms, "el_centro", 65.0)


@pytest.fixture(scope="module")
def offline(ms, gm):
    xg = gm.accel[:N]
    noise = atmds_noise(N, ms.n_atmds, DEFAULT_NOISE_STD, SEED)
    return {c: simulate(ms, xg, c, GAINS, noise=noise if c == "pca_atmd" else None)
            for c in ("uncontrolled", "pca_atmd")}


@pytest.fixture(scope="module")
def per_process(gm, tmp_path_factory):
    """uncontrolled + pca_atmd, one process per node (3 node sets + plant + recorder), with bags."""
    from pcatmd_sim.experiment.single_run import run_one

    out = tmp_path_factory.mktemp("multi_bags")
    runs = {}
    for case in ("uncontrolled", "pca_atmd"):
        t0 = time.monotonic()
        runs[case] = run_one({"ground_motion": gm, "case": case, "gains": GAINS, "config": str(CONFIG),
                              "launch": "modules", "duration_s": N * 0.005, "noise_seed": SEED,
                              "bag": str(out / case), "experiment_id": "multi-test"})
        print(f"{case}: {N} samples, per process, {time.monotonic() - t0:.1f} s")
    return runs


def _assert_equal_offline(resp, ref, what: str) -> None:
    for key in ("floor_abs_accel", "floor_disp", "stroke", "rel_velocity", "force"):
        err = _rel(getattr(resp, key), getattr(ref, key))
        print(f"{what} {ref.case} {key}: max relative difference {err:.2e}")
        assert err <= 1e-9, (what, ref.case, key, err)


def test_three_node_sets_per_process_equal_the_offline_multi_simulator(per_process, offline):
    for case, run in per_process.items():
        assert run["meta"]["passive_fallback_samples"] == 0, run["meta"]
        assert [a["fallback_events"] for a in run["meta"]["atmds"]] == [0, 0, 0]
        _assert_equal_offline(run["response"], offline[case], "per process")
    resp, ref = per_process["pca_atmd"]["response"], offline["pca_atmd"]
    assert _rel(resp.measured_accel, ref.measured_accel) <= 1e-9  # each ATMD its own seed (seed + i)
    assert np.all(np.max(np.abs(ref.force), axis=0) > 100.0)  # every ATMD pushes: the check means something


def test_three_node_sets_composed_equal_the_offline_multi_simulator(gm, offline, tmp_path):
    """Every node set in one process, each node in its set's namespace: the same numbers. (No bag
    here: a composed bag's completeness under a stalled recorder is tests/ros/test_lockstep_lossless.py's.)"""
    from pcatmd_sim.experiment.single_run import run_one

    run = run_one({"ground_motion": gm, "case": "pca_atmd", "gains": GAINS, "config": str(CONFIG),
                   "launch": "composed", "duration_s": N * 0.005, "noise_seed": SEED, "bag": None,
                   "run_dir": str(tmp_path)})
    assert run["meta"]["passive_fallback_samples"] == 0
    _assert_equal_offline(run["response"], offline["pca_atmd"], "composed")


def test_each_atmd_has_its_topics_in_its_own_namespace_only(per_process):
    from pcatmd_sim.bags.reader import load_bag

    bag = load_bag(per_process["pca_atmd"]["bag"])
    names = {n for n in bag.topics if n != "/diagnostics"}
    ns = next(n for n in names if n.endswith("/structure/response")).removesuffix("/structure/response")
    want = {f"{ns}/{t}" for t in ("ground/acceleration", "structure/response", "experiment/events",
                                  "experiment/run_metadata")}
    for name in ("floor10", "floor9", "floor8"):
        # one level per concept: the run, the ATMD, the signal (no floor or "atmd" twice)
        want |= {f"{ns}/atmd_{name}/{t}" for t in ("acceleration", "acceleration/filtered", "joint_states",
                                                   "force_command", "applied_gains")}
    # servo-velocity only would add velocity_reference; nothing else, nothing shared
    assert names - {n for n in names if n.endswith("/velocity_reference")} == want, sorted(names ^ want)
    for name in ("floor10", "floor9", "floor8"):
        assert len(bag.topics[f"{ns}/atmd_{name}/force_command"]) == N


def test_analyze_on_the_bags_gives_the_figures_of_simulate(per_process, offline, ms):
    """analyze's JSON (bags only) = the per-floor metrics of the offline runs: every floor, every ATMD,
    the roof and the worst floor -- what `simulate --config <multi> --json` prints."""
    from pcatmd_sim.bags.analysis import analyze_paths, format_table
    from pcatmd_sim.plant.metrics import building_weight, reference_floor
    from pcatmd_sim.plant.table5 import per_floor_record_metrics

    bag_dir = Path(per_process["pca_atmd"]["bag"]).parent
    evaluations, problems = analyze_paths([bag_dir])
    assert problems == [] and len(evaluations) == 1
    obj = evaluations[0].as_json()
    from helpers.bags import as_a_bag_gives_it

    # The bag's motor force is what the plant applied (reported one step later: none for the
    # last sample), never inferred from the command.
    want = per_floor_record_metrics(as_a_bag_gives_it(offline, ms.system.atmds), building_weight(ms),
                                    ms.names, ms.system.atmds, reference_floor(DEFAULT_NOISE_STD))

    def close(a, b, path):
        if isinstance(b, dict):
            for k in b:
                close(a[k], b[k], f"{path}.{k}")
        elif isinstance(b, list):
            assert len(a) == len(b), path
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                close(x, y, f"{path}[{i}]")
        elif isinstance(b, float):
            assert a == pytest.approx(b, rel=1e-9, abs=1e-12), path
        else:
            assert a == b, path

    for case in ("uncontrolled", "pca_atmd"):
        close(obj[case], want[case], case)
    atmds = obj["pca_atmd"]["atmds"]
    assert [a["floor"] for a in atmds] == [10, 9, 8]
    assert all({"peak_stroke_m", "peak_force_N", "rms_force_N"} <= set(a) for a in atmds)
    assert len(obj["pca_atmd"]["floors"]) == 10
    assert obj["pca_atmd"]["worst_floor"]["RL1_floor"] in range(1, 11)
    assert [g["namespace"] for g in obj["atmd_gains"]] == ["atmd_floor10", "atmd_floor9", "atmd_floor8"]
    text = format_table(evaluations)
    assert "worst RL1" in text and "floor9:" in text


def test_analyze_csv_and_plots_options_on_several_atmds(per_process, tmp_path):
    """--csv: one line per case; --out: the N-ATMD plots (per-floor profile, one per ATMD)."""
    import io

    from pcatmd_sim.cli.analyze import report

    bag_dir = Path(per_process["pca_atmd"]["bag"]).parent
    out, err = io.StringIO(), io.StringIO()
    evaluations, _ = report([bag_dir], out=tmp_path / "plots", fmt="csv", stream=out, err_stream=err)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("record,pga_gal,substitute_for,case,") and len(lines) == 3
    assert sorted(Path(p).name for p in evaluations[0].plots) == [
        "atmd_floor10.png", "atmd_floor8.png", "atmd_floor9.png", "floor_profile.png"]
    assert all(Path(p).stat().st_size > 10_000 for p in evaluations[0].plots)


def test_killing_one_controller_drops_only_that_atmd_to_passive(ms, gm, tmp_path):
    """Decentralisation (issue 11 pt 5): SIGKILL floor9's controller mid-run (run_one's
    kill_controller, what `experiment --kill-controller floor9@0.75` does). floor9 runs as a
    passive TMD (u = 0) from then to the end, floor10 and floor8 keep controlling every sample;
    the run's lines (experiment's table) say it and what it cost against every controller."""
    from pcatmd_sim.cli.experiment import fallback_lines, kill_cost_lines
    from pcatmd_sim.experiment.single_run import run_one
    from pcatmd_sim.plant.metrics import building_weight
    from pcatmd_sim.plant.table5 import per_floor_record_metrics

    n = 800  # 4 s: after the kill floor10/floor8 wait <= Δt per sample for floor9 (200 samples/s)
    xg = gm.accel[:n]
    res = run_one({"ground_motion": gm, "case": "pca_atmd", "gains": GAINS, "config": str(CONFIG),
                   "launch": "modules", "duration_s": n * 0.005, "noise_seed": None, "bag": None,
                   "kill_controller": ("floor9", 0.75), "run_dir": str(tmp_path)})
    meta, killed = res["meta"], res["response"]
    assert meta["controller_killed"] == {"atmd": "floor9", "after_samples": 150,
                                         "commands_seen": meta["controller_killed"]["commands_seen"]}
    cmd = killed.force
    i9 = ms.names.index("floor9")
    others = [i for i in range(3) if i != i9]
    atmds = meta["atmds"]
    assert [a["fallback_events"] for a in atmds] == [0, 1, 0]  # the other two never lost a sample
    passive = atmds[i9]["passive_fallback_samples"]
    first = n - passive
    # Mid-run, after the probe's 150 commands; the 150th may reach the probe and not the plant
    # before the SIGKILL (seen once under load: 149), as in the fault table's row.
    assert 149 <= first < n - 200, first
    assert passive == meta["passive_fallback_samples"]  # nobody else was passive
    assert np.all(cmd[first:, i9] == 0.0) and np.abs(cmd[first - 20:first, i9]).max() > 0  # then u = 0
    assert np.all(np.abs(cmd[first:, others]).max(axis=0) > 1e3)  # the others still push
    lines = fallback_lines(meta)
    assert any(line.strip().startswith(f"floor9 (floor 9): {passive} samples") for line in lines), lines
    # What it cost: the roof's reduction of the full decentralised run against this one.
    full = simulate(ms, xg, "pca_atmd", GAINS)
    unc = simulate(ms, xg, "uncontrolled")
    # Until the kill the run is the full one (no noise): the same numbers to 1e-9.
    assert _rel(killed.floor_abs_accel[:first], full.floor_abs_accel[:first]) <= 1e-9
    w = building_weight(ms)
    got = per_floor_record_metrics({"uncontrolled": unc, "pca_atmd": killed}, w, ms.names, ms.system.atmds)
    ref = per_floor_record_metrics({"uncontrolled": unc, "pca_atmd": full}, w, ms.names, ms.system.atmds)
    print(f"roof RL1 {ref['pca_atmd']['RL1_pct']:.1f} % with all three, {got['pca_atmd']['RL1_pct']:.1f} % "
          f"with floor9 passive from t = {first * 0.005:.2f} s")
    assert got["pca_atmd"]["atmds"][i9]["rms_force_N"] < ref["pca_atmd"]["atmds"][i9]["rms_force_N"]
    assert got["pca_atmd"]["RL1_pct"] < ref["pca_atmd"]["RL1_pct"]
    table = kill_cost_lines(got["pca_atmd"], ref["pca_atmd"], meta, 0.005)
    assert f"its ATMD passive from t = {first * 0.005:.3f} s" in table[0]
    assert f"roof RL1 {got['pca_atmd']['RL1_pct']:>6.1f} %" in table[1] and "floor9 passive" in table[1]
    assert f"roof RL1 {ref['pca_atmd']['RL1_pct']:>6.1f} %" in table[2] and "every controller" in table[2]


def test_a_node_of_a_list_form_config_needs_its_atmd(tmp_path):
    """With 3 ATMDs in the config, a filter node not told which one it serves refuses in one line."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-m", "pcatmd_control.nodes.filter_node", "--ros-args",
                        "--params-file", str(CONFIG), "-r", f"__ns:={_ns()}"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2, r.stderr
    assert "atmd: the config lists 3 ATMDs (floor10, floor9, floor8)" in r.stderr
    assert "Traceback" not in r.stderr


def test_killing_one_controller_composed_drops_only_that_atmd_to_passive(ms, gm, tmp_path):
    """``--kill-controller floor9@0.75 --launch composed``: every node in one process, floor9's
    controller node stopped (out of the executor) after its 150th command. Lock-step makes it
    exact: floor9 is passive from sample 150 to the end, floor10 and floor8 never miss a sample,
    and up to the kill the run is the full offline one (1e-9)."""
    from pcatmd_sim.cli.experiment import fallback_lines
    from pcatmd_sim.experiment.single_run import run_one

    n = 600
    res = run_one({"ground_motion": gm, "case": "pca_atmd", "gains": GAINS, "config": str(CONFIG),
                   "launch": "composed", "duration_s": n * 0.005, "noise_seed": None, "bag": None,
                   "kill_controller": ("floor9", 0.75), "run_dir": str(tmp_path)})
    meta, killed = res["meta"], res["response"]
    assert meta["controller_killed"] == {"atmd": "floor9", "after_samples": 150, "commands_seen": 150}
    i9 = ms.names.index("floor9")
    others = [i for i in range(3) if i != i9]
    assert [a["fallback_events"] for a in meta["atmds"]] == [0, 1, 0]
    assert [a["passive_fallback_samples"] for a in meta["atmds"]] == [0, n - 150, 0]
    cmd = killed.force
    assert np.all(cmd[150:, i9] == 0.0) and np.abs(cmd[130:150, i9]).max() > 0
    assert np.all(np.abs(cmd[150:, others]).max(axis=0) > 1e3)  # the others still push
    full = simulate(ms, gm.accel[:n], "pca_atmd", GAINS)
    assert _rel(killed.floor_abs_accel[:151], full.floor_abs_accel[:151]) <= 1e-9
    assert _rel(killed.force[:150], full.force[:150]) <= 1e-9
    assert _rel(killed.force[150:, others], full.force[150:, others]) > 1e-6  # floor9's loss shows
    lines = fallback_lines(meta)
    assert any(line.strip().startswith(f"floor9 (floor 9): {n - 150} samples") for line in lines), lines
