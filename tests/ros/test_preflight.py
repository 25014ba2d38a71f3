"""The real-time pre-flight: the decision as a pure function of the measured round trip and the
sample period, the figures from the plant's latencies, the CLI's option checks, and one real
lock-step pre-flight run of each kind (no wall time asserted: the verdict must follow the figures
whichever way this machine's load makes them come out)."""

from __future__ import annotations

import json
import math
import uuid

import numpy as np
import pytest
from helpers.runs import RunStarted, stop_at_run_one
from pcatmd_sim.experiment.preflight import (
    DEFAULT_FRACTION,
    PREFLIGHT_SAMPLES,
    WARMUP_SAMPLES,
    decide,
    measure,
    node_processes,
    round_trips,
)

DT = 0.005


def test_preflight_passes_a_p99_within_the_share_of_the_period():
    v = decide(0.0012, 0.0029, DT, samples=280, launch="composed", processes=1)
    assert v.ok
    assert v.line.startswith("pre-flight passed:")
    assert "p99 2.90 ms = 58 % of Δt 5 ms" in v.line


def test_preflight_at_exactly_the_share_passes_and_just_above_is_refused():
    assert decide(0.001, DEFAULT_FRACTION * DT, DT).ok
    assert not decide(0.001, DEFAULT_FRACTION * DT * 1.001, DT).ok


def test_refusal_is_one_line_naming_the_measurement_the_margin_and_what_would_fit():
    v = decide(0.0021, 0.0031, DT, samples=280, launch="installed", processes=3, loadavg_1min=4.2)
    assert not v.ok
    assert "\n" not in v.line
    assert v.line.startswith("pre-flight refused real time:")
    # what it measured, with the machine's load
    assert "median 2.10 ms, p99 3.10 ms = 62 % of Δt 5 ms" in v.line
    assert "280 samples" in v.line and "3 node processes" in v.line and "load average 4.2" in v.line
    # the margin it needs
    assert "p99 <= 60 % of Δt (3.00 ms)" in v.line
    # what would fit: composed, a longer sample time (p99 / 0.6 = 5.17 ms), fewer processes
    assert "--launch composed" in v.line
    assert "at least 5.2 ms" in v.line
    assert "fewer node processes" in v.line
    assert "--no-preflight" in v.line


def test_a_composed_refusal_does_not_suggest_composed():
    v = decide(0.003, 0.004, DT, launch="composed", processes=1)
    assert not v.ok
    assert "--launch composed" not in v.line
    assert "at least 6.7 ms" in v.line


def test_unanswered_samples_are_refused_without_a_sample_time_to_suggest():
    v = decide(0.001, math.inf, DT, launch="modules", samples=280, unanswered=3)
    assert not v.ok
    assert "p99 no answer (3 of 280 samples never answered" in v.line
    assert "sample time" not in v.line and "--launch composed" in v.line
    assert v.as_dict()["p99_s"] is None  # JSON-ready: no Infinity in the run metadata


def test_a_hand_started_refusal_suggests_composing_the_nodes():
    v = decide(0.003, 0.004, DT, launch="hand-started", processes=3)
    assert "the nodes composed in one process" in v.line and "fewer node processes" in v.line


def test_unanswered_counts_the_samples_without_an_answer_after_the_warm_up():
    from pcatmd_sim.experiment.preflight import unanswered

    lat = np.full(100, 0.001)
    lat[:WARMUP_SAMPLES] = np.nan  # start-up: not counted
    lat[[40, 60]] = [np.nan, np.inf]
    assert unanswered(lat) == 2
    two = np.column_stack([np.full(100, 0.001), np.full(100, 0.002)])
    two[50, 0] = np.nan
    assert unanswered(two) == 1


def test_the_fraction_is_the_one_given():
    assert decide(0.001, 0.0035, DT, fraction=0.8).ok
    assert not decide(0.001, 0.0035, DT, fraction=0.5).ok
    with pytest.raises(ValueError, match="fraction"):
        decide(0.001, 0.002, DT, fraction=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        decide(0.001, 0.002, 0.0)


def test_round_trips_leave_out_the_warm_up_and_take_the_slowest_atmd():
    lat = np.full(100, 0.001)
    lat[:WARMUP_SAMPLES] = 1.0  # start-up: not the loop
    lat[-1] = 0.004
    p50, p99, n = round_trips(lat)
    assert n == 100 - WARMUP_SAMPLES and p50 == pytest.approx(0.001)
    assert 0.001 < p99 <= 0.004
    two = np.column_stack([np.full(100, 0.001), np.full(100, 0.002)])
    assert round_trips(two)[0] == pytest.approx(0.002)  # the step waits for every ATMD
    two[50, 1] = np.nan
    assert round_trips(two)[1] == math.inf  # an unanswered sample


def test_node_processes_of_each_shape():
    assert node_processes("installed", 1, "force", False) == 3
    assert node_processes("modules", 3, "servo-velocity", True) == 1 + 3 * 3 + 1
    assert node_processes("composed", 3, "force", True) == 2


@pytest.mark.parametrize("bad", ["0", "1.5", "nan", "-0.2"])
def test_preflight_fraction_out_of_range_is_one_line_exit_2(capsys, bad):
    from pcatmd_sim.cli import main

    rc = main(["experiment", "--record", "el_centro", "--clock", "realtime", "--preflight-fraction", bad])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "--preflight-fraction: a share of the sample period, 0 < F <= 1" in err


def test_lockstep_and_no_preflight_start_no_preflight(monkeypatch, capsys, tmp_path):
    from pcatmd_sim.cli import main

    seen = stop_at_run_one(monkeypatch)
    for extra in (["--clock", "lockstep"], ["--clock", "realtime", "--no-preflight"],
                  ["--clock", "realtime"]):
        seen.clear()
        with pytest.raises(RunStarted):
            main(["experiment", "--record", "el_centro", "--duration", "1", "--out",
                  str(tmp_path / uuid.uuid4().hex), "--namespace", f"/pf_{uuid.uuid4().hex[:8]}", *extra])
        first = seen[0]
        if extra[-1] == "realtime":  # the pre-flight runs first: lock-step, no bag, same launch
            assert first["clock"] == "lockstep" and first["bag"] is None and first["run_id"] == "preflight"
            assert first["launch"] == "installed" and len(first["ground_motion"].accel) == PREFLIGHT_SAMPLES
        else:
            assert first["clock"] == extra[1] and first["case"] == "uncontrolled"


@pytest.mark.ros
def test_a_real_preflight_reports_figures_its_verdict_follows(paper_config):
    v = measure({"config": str(paper_config), "launch": "composed", "actuator": "force"}, DT, 1)
    assert v.samples == PREFLIGHT_SAMPLES - WARMUP_SAMPLES
    assert math.isfinite(v.p50_s) and 0 < v.p50_s <= v.p99_s
    assert v.ok == (v.p99_s <= DEFAULT_FRACTION * DT)
    assert v.line == decide(v.p50_s, v.p99_s, DT, samples=v.samples, launch="composed", processes=1,
                            steps_per_s=v.steps_per_s, loadavg_1min=v.loadavg_1min).line


@pytest.mark.ros
def test_hand_started_plant_preflight_counts_its_round_trips_then_runs_or_refuses(paper_config, tmp_path):
    from pcatmd_sim.experiment.launcher import LaunchError, run_graph
    from pcatmd_sim.ground_motions import load_record

    xg = load_record("el_centro", pga_gal=65, dt=DT).accel[:100]
    try:
        r = run_graph(params_file=paper_config, ground_accel=xg, case="pca_atmd", clock="realtime",
                      namespace=f"/pf_{uuid.uuid4().hex[:8]}", mode="modules", run_dir=tmp_path,
                      plant_params={"preflight_samples": 40, "preflight_fraction": 1.0})
    except LaunchError as err:  # this machine's loop did not fit: refused in the plant's one line
        assert "pre-flight refused real time" in str(err) or "pre-flight refused" in _plant_log(tmp_path)
        return
    pf = r["meta"]["preflight"]
    assert pf["samples"] == 40 and pf["ok"] and pf["launch"] == "hand-started"
    assert pf["p99_s"] <= 1.0 * DT
    assert r["meta"]["samples"] == 100  # then the run itself played every sample


def _plant_log(run_dir) -> str:
    return "".join(p.read_text(errors="replace") for p in run_dir.rglob("plant_node*.log"))


def test_hop_breakdown_cuts_each_step_into_its_hops_in_order():
    from pcatmd_sim.bench.hops import breakdown

    ns = "/x"
    acc, filt = f"{ns}/floor3/acceleration", f"{ns}/floor3/acceleration/filtered"
    cmd = f"{ns}/atmd/force_command"
    events = []
    for k in range(5):  # one step every 1000 ns: each segment 100 ns apart
        t = k * 1000
        events += [(t, "pub_begin", acc), (t + 100, "pub_end", acc), (t + 200, "cb_begin", acc),
                   (t + 300, "pub_begin", filt), (t + 400, "pub_end", filt), (t + 450, "cb_end", acc),
                   (t + 500, "cb_begin", filt), (t + 600, "pub_begin", cmd), (t + 700, "pub_end", cmd),
                   (t + 800, "cb_begin", cmd)]
    events.append((5000, "pub_begin", acc))
    b = breakdown(sorted(events), ns, warmup=1)
    assert b["step"]["n"] == 4 and b["step"]["median_s"] == pytest.approx(1000e-9)
    assert b["hop plant -> filter"]["median_s"] == pytest.approx(100e-9)
    assert b["round trip (publish -> command)"]["median_s"] == pytest.approx(800e-9)
    assert b["plant callback to the next sample"]["median_s"] == pytest.approx(200e-9)
    # the segments of a step add up to the step
    parts = [v["mean_s"] for k, v in b.items() if not k.startswith(("step", "round trip"))]
    assert sum(parts) == pytest.approx(b["step"]["mean_s"])


def test_a_passed_preflight_goes_into_every_runs_spec_and_the_run_metadata(monkeypatch, tmp_path):
    import pcatmd_sim.experiment.preflight as pf_mod
    from pcatmd_sim.cli import main

    from pcatmd_msgs_json import decode, encode, run_metadata

    passed = decide(0.0005, 0.0012, DT, samples=280, launch="installed", processes=3)
    monkeypatch.setattr(pf_mod, "measure", lambda *a, **k: passed)
    seen = stop_at_run_one(monkeypatch)
    with pytest.raises(RunStarted):
        main(["experiment", "--record", "el_centro", "--clock", "realtime", "--duration", "1", "--out",
              str(tmp_path / "new"), "--namespace", f"/pf_{uuid.uuid4().hex[:8]}"])
    assert seen[0]["case"] == "uncontrolled" and seen[0]["preflight"] == passed.as_dict()
    md = run_metadata(run_id="r1", specimen_name="paper", specimen_parameters={}, record_key="el_centro",
                      substitute_for=None, provenance=None, pga_gal=65.0, case="pca_atmd",
                      gains={"Ga": 1.0, "ga": 0.5}, filter_sos=None, clock="realtime", actuator="force",
                      noise=None, preflight=seen[0]["preflight"])
    assert decode(encode(md, "run_metadata"), "run_metadata")["preflight"]["p99_s"] == pytest.approx(0.0012)


def test_analyze_prints_a_real_time_runs_preflight_under_the_table_and_in_json(tmp_path, capsys):
    from pcatmd_control.config.specimen import default_config_path, load_specimen
    from pcatmd_control.model.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.cli import main
    from pcatmd_sim.ground_motions.library import load_record
    from pcatmd_sim.plant.offline import simulate_all

    from pcatmd_msgs_json import run_metadata

    spec = load_specimen(default_config_path())
    xg = load_record("el_centro", 65.0, spec.dt).accel[:600]
    res = simulate_all(spec, xg, PAPER_GAINS, None, np.zeros(xg.size), cases=("uncontrolled", "pca_atmd"))
    passed = decide(0.0005, 0.0012, DT, samples=280, launch="composed", processes=1).as_dict()
    for case in ("uncontrolled", "pca_atmd"):
        gains = None if case == "uncontrolled" else {"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga}
        md = run_metadata(run_id=case, specimen_name=spec.name, specimen_parameters={},
                          record_key="el_centro", substitute_for=None, provenance=None, pga_gal=65.0,
                          case=case, gains=gains,
                          filter_sos=None, clock="realtime", actuator="force", noise=None, dt_s=spec.dt,
                          experiment_id="pf-test", preflight=passed)
        write_response_bag(tmp_path / case, res[case], md)
    assert main(["analyze", str(tmp_path / "uncontrolled"), str(tmp_path / "pca_atmd")]) == 0
    out = capsys.readouterr().out
    assert f"real-time {passed['line']} (el_centro)" in out
    assert main(["analyze", str(tmp_path / "uncontrolled"), str(tmp_path / "pca_atmd"), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj[0]["preflight"]["ok"] is True and obj[0]["preflight"]["p99_s"] == pytest.approx(0.0012)


@pytest.mark.ros
def test_a_real_time_run_that_passes_its_preflight_starts_and_carries_the_verdict(
        monkeypatch, capfd, tmp_path):
    """The pass path, whatever this machine's speed: the pre-flight's figures are the stand-in's
    (a loop well inside the period; the measurement itself is the test above), and what follows
    is real: the line on stderr, then both real-time runs of the record, each bag's metadata
    carrying the verdict."""
    import pcatmd_sim.experiment.preflight as pf_mod
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.cli import main

    asked: list[dict] = []

    def passing(spec, dt_s, n_atmds, fraction=DEFAULT_FRACTION, samples=PREFLIGHT_SAMPLES, run_one=None):
        asked.append(dict(spec, dt_s=dt_s, n_atmds=n_atmds, fraction=fraction))
        return decide(0.0004, 0.0009, dt_s, fraction, samples=samples - WARMUP_SAMPLES, launch=spec["launch"],
                      processes=node_processes(spec["launch"], n_atmds, spec["actuator"], False))

    monkeypatch.setattr(pf_mod, "measure", passing)
    out = tmp_path / "bags"
    rc = main(["experiment", "--record", "el_centro", "--pga-gal", "65", "--gains", "paper", "--no-noise",
               "--duration", "0.5", "--clock", "realtime", "--launch", "composed", "--json",
               "--allow-limit-violations", "--out", str(out), "--namespace", f"/pfp_{uuid.uuid4().hex[:8]}"])
    cap = capfd.readouterr()  # fd capture: rclpy's EventsExecutor enables faulthandler on stderr
    assert rc == 0, cap.err[-2000:]
    assert len(asked) == 1 and asked[0]["launch"] == "composed" and asked[0]["dt_s"] == DT
    passed = [ln for ln in cap.err.splitlines() if ln.strip().startswith("pre-flight passed:")]
    assert len(passed) == 1
    obj = json.loads(cap.out)[0]
    assert obj["preflight"]["ok"] is True
    for case in ("uncontrolled", "pca_atmd"):
        assert obj["runs"][case]["samples"] == 100  # the real-time run started and played its record
        assert sum(ln.startswith(f"  {case}: 100 samples in ") for ln in cap.err.splitlines()) == 1
        md = load_run(out / case).metadata
        assert md["clock"] == "realtime" and md["preflight"]["ok"] is True
        assert md["preflight"]["line"] == passed[0].strip()
