"""`pcatmd design`: gains file, report, plots and the JSON object."""

from __future__ import annotations

import json

import pytest
from pcatmd_control.specimen import load_gains, load_specimen
from pcatmd_sim.cli import main


def test_design_json_gains_file_report_and_plots(tmp_path, paper_config, capsys):
    out = tmp_path / "design"
    rc = main(["design", "--config", str(paper_config), "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert rc == 0
    result = json.loads(captured.out)  # exactly one JSON object on stdout
    for key in ("natural_frequencies_hz", "modal_participation_pct", "gains", "cost_J", "cost_J_paper_gains",
                "stable_range_pct", "h2_norms", "atmd_phase_first_mode_deg"):
        assert key in result
    assert [round(f, 3) for f in result["natural_frequencies_hz"]] == [1.429, 5.055, 7.274]
    assert result["cost_J"] <= result["cost_J_paper_gains"]
    for point in ("designed_gains", "paper_gains"):
        for g in ("Ga", "ga"):
            lo, hi = result["stable_range_pct"][point][g]
            assert lo <= 100 <= hi
    assert set(result["h2_norms"]) >= {"uncontrolled", "passive", "pca", "lqr"}
    # The gains file is a ROS 2 params file that the nodes' loader reads back exactly.
    gains = load_gains(out / "gains.yaml")
    assert gains.Ga == result["gains"]["Ga"] and gains.ga == result["gains"]["ga"]
    report = (out / "report.txt").read_text()
    assert "J at paper gains" in report and "stable ranges" in report
    for png in ("frf_displacement.png", "frf_acceleration.png", "atmd_phase.png", "stability_Ga.png",
                "stability_ga.png", "filter_bode.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert "pcatmd design:" in captured.err  # progress on stderr, not mixed into the JSON


def test_design_from_paper_start_agrees_and_margin_override(tmp_path, paper_config, capsys):
    rc = main(["design", "--config", str(paper_config), "--out", str(tmp_path), "--json", "--no-plots",
               "--start", "paper"])
    paper_start = json.loads(capsys.readouterr().out)
    rc2 = main(["design", "--config", str(paper_config), "--out", str(tmp_path), "--json", "--no-plots"])
    neutral = json.loads(capsys.readouterr().out)
    assert rc == rc2 == 0
    assert paper_start["cost_J"] == pytest.approx(neutral["cost_J"], rel=1e-6)
    spec = load_specimen(paper_config)
    assert neutral["margin"]["max_spectral_radius"] == spec.design.max_spectral_radius
    rc3 = main(["design", "--config", str(paper_config), "--out", str(tmp_path), "--no-plots",
                "--max-spectral-radius", "1.5"])
    assert rc3 == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("pcatmd design: error:") and "max_spectral_radius" in err[-1]
