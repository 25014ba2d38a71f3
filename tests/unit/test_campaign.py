"""Campaign runner: one bag per run, report from the bags, and an interrupted campaign resumes
without redoing finished runs (the interrupted run's partial bag is moved aside and redone).

run_one here is a stand-in experiment: the offline simulator's response written as a real bag
(pcatmd_sim.bags.synth) -- not a mock of rclpy."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.bags.synth import write_response_bag
from pcatmd_sim.experiment.campaign import run_campaign
from pcatmd_sim.plant.metrics import building_weight, record_metrics
from pcatmd_sim.plant.offline import simulate

from pcatmd_msgs_json import run_metadata

SPECIMEN = load_specimen(default_config_path())
N = 500  # 2.5 s at 200 Hz: enough for a resonant response, small bags


def ground(key: str, pga_gal: float) -> np.ndarray:
    f = {"rec_a": 1.43, "rec_b": 1.2}[key]  # near the first mode (1.429 Hz)
    t = np.arange(N) * SPECIMEN.dt
    return pga_gal / 100.0 * np.sin(2 * np.pi * f * t) * np.minimum(t / 0.5, 1.0)


class StandIn:
    """run_one: simulate offline, write the bag; optionally 'crash' on a given call."""

    def __init__(self, crash_on: int | None = None) -> None:
        self.calls: list[tuple[str, str]] = []
        self.crash_on = crash_on

    def __call__(self, spec: dict) -> dict:
        self.calls.append((spec["record"], spec["case"]))
        xg = ground(spec["record"], spec["pga_gal"])
        resp = simulate(SPECIMEN, xg, spec["case"], PAPER_GAINS)
        md = run_metadata(run_id=f"{spec['record']}-{spec['case']}", specimen_name=SPECIMEN.name,
                          specimen_parameters={}, record_key=spec["record"], substitute_for=None,
                          provenance=None, pga_gal=spec["pga_gal"], case=spec["case"],
                          gains=spec.get("gains"), filter_sos=None, clock=spec["clock"],
                          actuator=spec["actuator"], noise=None, dt_s=SPECIMEN.dt)
        if len(self.calls) == self.crash_on:
            write_response_bag(spec["bag_path"], resp, md, stop_after=N // 2)  # killed mid-run
            raise KeyboardInterrupt
        write_response_bag(spec["bag_path"], resp, md)
        return {"record": spec["record"], "case": spec["case"]}


SETTINGS = {"gains": {"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga}, "noise_seed": None, "clock": "lockstep",
            "actuator": "force"}
CASES = [("rec_a", 65.0), ("rec_b", 55.0)]


def test_interrupted_campaign_resumes_without_redoing_finished_runs(tmp_path):
    first = StandIn(crash_on=2)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(tmp_path / "c", CASES, first, progress=False, settings=SETTINGS)
    assert first.calls == [("rec_a", "uncontrolled"), ("rec_a", "pca_atmd")]
    assert (tmp_path / "c" / "rec_a" / "uncontrolled" / "metadata.yaml").is_file()
    assert not (tmp_path / "c" / "rec_a" / "pca_atmd" / "metadata.yaml").exists()
    mtime = (tmp_path / "c" / "rec_a" / "uncontrolled" / "metadata.yaml").stat().st_mtime_ns

    second = StandIn()
    report = run_campaign(tmp_path / "c", CASES, second, progress=False, settings=SETTINGS)
    assert second.calls == [("rec_a", "pca_atmd"), ("rec_b", "uncontrolled"), ("rec_b", "pca_atmd")]
    assert (tmp_path / "c" / "rec_a" / "uncontrolled" / "metadata.yaml").stat().st_mtime_ns == mtime
    aside = list((tmp_path / "c" / "rec_a").glob("pca_atmd.incomplete-*"))
    assert len(aside) == 1  # the partial bag is kept for inspection, not analysed

    # The report is the bags' evaluation, equal to the offline metrics of the same runs.
    data = json.loads((tmp_path / "c" / "report.json").read_text())
    assert [r["record"] for r in data["records"]] == ["rec_a", "rec_b"] and data["problems"] == []
    for rec in data["records"]:
        xg = ground(rec["record"], rec["pga_gal"])
        offline = {c: simulate(SPECIMEN, xg, c, PAPER_GAINS) for c in ("uncontrolled", "pca_atmd")}
        m = record_metrics(offline, building_weight(SPECIMEN))["pca_atmd"]
        assert rec["pca_atmd"]["RL1_pct"] == pytest.approx(m.RL1_pct, rel=1e-12)
        assert rec["pca_atmd"]["RL2_pct"] == pytest.approx(m.RL2_pct, rel=1e-12)
        assert rec["pca_atmd"]["peak_stroke_m"] == pytest.approx(m.peak_stroke_m, rel=1e-9)
        assert all(p.endswith(".png") for p in rec["plots"])
    assert "rec_a" in report.read_text() and (tmp_path / "c" / "report.csv").is_file()

    third = StandIn()
    run_campaign(tmp_path / "c", CASES, third, progress=False, settings=SETTINGS)
    assert third.calls == []  # everything finished: nothing is redone


def test_resume_with_other_settings_is_refused(tmp_path):
    run_campaign(tmp_path / "c", CASES[:1], StandIn(), progress=False, settings=SETTINGS)
    with pytest.raises(PcatmdError, match="other cases or settings"):
        run_campaign(tmp_path / "c", CASES[:1], StandIn(), progress=False,
                     settings={**SETTINGS, "clock": "realtime"})


def test_bad_cases_are_one_line_errors(tmp_path):
    with pytest.raises(PcatmdError, match=r"cases\[0\]: pga_gal must be > 0"):
        run_campaign(tmp_path / "c", [("rec_a", -5.0)], StandIn(), progress=False)
    with pytest.raises(PcatmdError, match="each record may appear once"):
        run_campaign(tmp_path / "c", [("rec_a", 5.0), ("rec_a", 6.0)], StandIn(), progress=False)
