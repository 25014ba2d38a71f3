"""`pcatmd design`: gains file, report, plots and the JSON object."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
import yaml
from conftest import run_pcatmd as _run
from helpers.paths import TALL1
from pcatmd_control.config.specimen import load_gains, load_specimen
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
                "stability_ga.png", "stability_map.png", "filter_bode.png"):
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
    assert err[-1].startswith("pcatmd design: error:") and "max-spectral-radius" in err[-1]


def _json_run(capsys, *argv: str) -> dict:
    rc = main(["design", *argv, "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    return json.loads(captured.out)


def test_default_design_is_robust_and_reports_margins_beside_the_nominal_and_paper_gains(
        tmp_path, paper_config, capsys):
    """Issue 10 pts 1, 2, 4: the JSON's `robustness` and `stability_map`, the report's table."""
    out = tmp_path / "robust"
    r = _json_run(capsys, "--config", str(paper_config), "--out", str(out), "--no-plots")
    nom = _json_run(capsys, "--config", str(paper_config), "--out", str(tmp_path / "nom"), "--no-plots",
                    "--nominal")
    rb = r["robustness"]
    assert r["design"] == rb["design"] == "robust" and nom["design"] == "nominal"
    assert rb["gain_margin_db"]["Ga"]["up"] >= 20 * math.log10(2) - 1e-6  # 6 dB
    assert rb["gain_margin_db"]["ga"]["up"] >= 20 * math.log10(1.25) - 1e-6
    assert rb["gain_margin_db"]["Ga"]["down"] is None  # stable down to zero gain: -inf dB
    assert r["stable_range_pct"]["designed_gains"]["Ga"][1] >= 200.0
    assert nom["stable_range_pct"]["designed_gains"]["Ga"][1] < 140.0  # what the default fixes
    # J against --nominal's own J, as the issue measures it.
    assert r["cost_J_nominal_optimum"] == pytest.approx(nom["cost_J"], rel=1e-9)
    assert 0 <= rb["cost_of_robustness_pct"] == pytest.approx(100 * (r["cost_J"] / nom["cost_J"] - 1))
    assert rb["cost_of_robustness_pct"] <= 0.5 and nom["robustness"]["cost_of_robustness_pct"] == 0.0
    assert rb["active_constraints"] == ["command delay 2 samples"] and "command delay 2" in rb["decided_by"]
    assert rb["required"]["command_delay_samples"] == 2
    # The delay margin: at least the 2 samples the design keeps (10 ms), none for --nominal (its
    # loop is unstable with the command held one sample), 3 for the paper's gains.
    dm = r["delay_margin"]
    assert dm["required_samples"] == 2 and dm["sample_time_ms"] == pytest.approx(5.0)
    assert dm["designed"]["samples"] == 2 and dm["designed"]["ms"] == pytest.approx(10.0)
    assert max(dm["designed"]["spectral_radius_by_delay"][:3]) < 1.0
    assert dm["designed"]["spectral_radius_by_delay"][3] > 1.0
    assert dm["nominal_optimum"]["samples"] == 0 and dm["nominal_optimum"]["ms"] == 0.0
    assert dm["paper_gains"]["samples"] == 3 and dm["paper_gains"]["ms"] == pytest.approx(15.0)
    assert nom["delay_margin"]["designed"]["samples"] == 0
    assert rb["worst_case_spectral_radius"]["value"] < 1 and rb["stable_fraction"] == 1.0
    assert rb["min_damping_ratio"]["over_stable_models"] == rb["min_damping_ratio"]["models"] == 640
    assert rb["worst_case_spectral_radius"]["model"].startswith("k ")
    paper = rb["paper_gains"]
    assert paper["stable"] and paper["stable_fraction"] < 1.0  # the paper's gains fail some corners
    assert paper["min_damping_ratio"]["over_stable_models"] < 640 and paper["min_damping_ratio"]["value"] > 0
    es = rb["error_set"]
    pcts = ("storey_stiffness_pct", "floor_mass_pct", "atmd_stiffness_pct", "atmd_damping_pct",
            "atmd_mass_pct")
    assert [es[k] for k in pcts] == [10.0, 10.0, 10.0, 10.0, 5.0]
    assert es["models_checked"] == 640 and es["all_corners"]
    smap = r["stability_map"]
    assert set(smap["points"]) == {"paper", "nominal_optimum", "designed"}
    assert smap["points"]["nominal_optimum"] == nom["gains"]
    assert len(smap["spectral_radius"]) == len(smap["ga"])
    assert len(smap["spectral_radius"][0]) == len(smap["Ga"])
    report = (out / "report.txt").read_text()
    header = next(line for line in report.splitlines() if "nominal opt." in line)
    assert header.split() == ["designed", "nominal", "opt.", "paper", "gains"]
    assert "cost of robustness: J +0.11" in report
    assert "decided by: constraint decided: command delay 2 samples" in report
    assert "delay margin (the command held d extra samples of 5 ms; required: stable for d = 0..2)" in report
    assert "designed         2 samples (10 ms)" in report and "paper gains      3 samples (15 ms)" in report
    assert "(robust, start: neutral)" in report


def _tree_with(paper_config, edit) -> dict:
    tree = yaml.safe_load(paper_config.read_text())
    edit(tree["/**"]["ros__parameters"]["specimen"])
    return tree


def test_building_where_the_paper_gains_are_unstable_designs_and_says_so(tmp_path, paper_config, capsys):
    """Issue 9 / issue 10 pt 5: a light ATMD (0.3 + 0.5 kg, tuned like Table 2) makes the paper's
    gains unstable; design, report and Monte Carlo run and say so (no TypeError)."""
    def light(s):
        s["atmd"].update(slider_mass_kg=0.3, inertial_mass_kg=0.5, stiffness_n_per_m=64.5166,
                         damping_n_s_per_m=2.87370)
    cfg = tmp_path / "light.yaml"
    cfg.write_text(yaml.safe_dump(_tree_with(paper_config, light)))
    out = tmp_path / "out"
    r = _json_run(capsys, "--config", str(cfg), "--out", str(out), "--check-robustness", "20")
    assert not r["paper_gains_stable"] and r["cost_J_paper_gains"] is None
    assert r["stable_range_pct"]["paper_gains"] is None
    assert r["delay_margin"]["paper_gains"] is None  # not the paper's specimen: its gains are not reported
    assert r["atmd_phase_first_mode_deg_paper_gains"] is None
    assert r["robustness"]["paper_gains"]["gain_margin_db"]["Ga"]["stable"] is False
    assert r["stable_range_pct"]["designed_gains"]["Ga"][1] >= 200.0
    assert r["stable_range_pct"]["designed_gains"]["ga"][1] >= 125.0
    mc = r["monte_carlo"]
    assert mc["designed"]["stable_count"] == 20 and mc["paper"]["stable_count"] == 0
    assert mc["paper"]["RL1_pct"] is None and mc["designed"]["RL1_pct"]["min"] > 0
    report = (out / "report.txt").read_text()
    assert "the paper's gains (Ga = 420.7233, ga = 0.9026) are UNSTABLE on this specimen" in report
    assert "J at paper gains = - (the paper's gains are unstable on this specimen)" in report
    assert "paper gains     stable 0.0 % (0/20)" in report
    assert (out / "stability_map.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("edit", "message"), [
    (lambda s: s["building"].update(damping_ratios=[1.5]),
     "building.damping_ratios: every value must be in [0, 1)"),
    (lambda s: s["building"].update(damping_ratios=[0.5]), "no positive gains to report"),
])
def test_no_negative_gain_is_ever_reported_as_a_design(tmp_path, paper_config, capsys, edit, message):
    """Issue 9: damping ratio 1.5 designed Ga = -9.7 and called it an interior minimum."""
    cfg = tmp_path / "damped.yaml"
    cfg.write_text(yaml.safe_dump(_tree_with(paper_config, edit)))
    for extra in ([], ["--nominal"]):
        rc = main(["design", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-plots", *extra])
        captured = capsys.readouterr()
        assert rc == 2 and captured.out == ""
        lines = captured.err.strip().splitlines()
        assert lines[-1].startswith("pcatmd design: error:") and message in lines[-1]
        assert "Traceback" not in captured.err
    assert not (tmp_path / "out" / "gains.yaml").exists()


@pytest.mark.parametrize("argv", [["--check-robustness", "-1"], ["--seed", "-3"]])
def test_bad_monte_carlo_options_exit_2_with_one_line(tmp_path, paper_config, capsys, argv):
    rc = main(["design", "--config", str(paper_config), "--out", str(tmp_path), "--no-plots", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and argv[0] in err[0]


def test_margins_no_gains_can_meet_are_named_in_one_line(tmp_path, paper_config, capsys):
    """Issue 10 pt 5: a spectral-radius limit below what the error set's worst corner allows."""
    rc = main(["design", "--config", str(paper_config), "--out", str(tmp_path), "--no-plots",
               "--max-spectral-radius", "0.99934"])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert rc == 2 and captured.out == "" and "Traceback" not in captured.err
    assert lines[-1].startswith("pcatmd design: error: design: no gains meet the margins: ")
    assert "model k -10/-10/-10 %" in lines[-1] and "cannot be met" in lines[-1]
    # The stage line, the optimisers' progress lines (after 2 s: pcatmd_control.design.progress), the error.
    progress = re.compile(r"^pcatmd design: .+: (iteration|evaluation) \d+")
    assert len([ln for ln in lines if not progress.match(ln)]) <= 2
    assert not (tmp_path / "gains.yaml").exists()


def _design_json(argv, capsys) -> dict:
    rc = main(["design", *argv, "--json", "--no-plots", "--nominal"])
    assert rc == 0
    return json.loads(capsys.readouterr().out)


def test_design_filter_on_the_paper_frame_gives_back_the_printed_filter(tmp_path, paper_config, capsys):
    """--design-filter (issue 11 pt 1): the filter designed for the frame's modes replaces the
    config's; on the paper's frame it is the printed one (denominators to 1e-9)."""
    from pcatmd_control.config.specimen import load_specimen

    r = _design_json(["--config", str(paper_config), "--out", str(tmp_path), "--design-filter"], capsys)
    fd = r["filter_design"]
    assert fd["ok"] is True and fd["target_mode"] == 1 and len(fd["modes"]) == 3
    printed = load_specimen(paper_config).filter.sos
    np.testing.assert_allclose(np.asarray(fd["sos"])[:, 3:], printed[:, 3:], rtol=1e-9, atol=1e-9)
    assert (tmp_path / "report.txt").read_text().startswith("filter (--design-filter")


def test_design_filter_designs_the_gains_with_the_designed_filter(tmp_path, repo_root, capsys):
    """The 10-storey building given the paper frame's filter (wrong there): --design-filter puts
    back the filter designed for its modes, and the gains are those designed with that filter."""
    import yaml

    good = repo_root / "config" / "sadek_10storey.yaml"
    paper_sos = yaml.safe_load((repo_root / "config" / "paper_specimen.yaml").read_text())[
        "/**"]["ros__parameters"]["specimen"]["filter"]["sos"]
    tree = yaml.safe_load(good.read_text())
    tree["/**"]["ros__parameters"]["specimen"]["filter"]["sos"] = paper_sos
    bad = tmp_path / "wrong_filter.yaml"
    bad.write_text(yaml.safe_dump(tree))
    ref = _design_json(["--config", str(good), "--out", str(tmp_path / "a")], capsys)
    # With the paper frame's filter (cut-offs around 1.4 Hz, the building's mode 1 is 0.6 Hz) no
    # positive gains lower J: the design says so ...
    rc = main(["design", "--config", str(bad), "--out", str(tmp_path / "b"), "--json", "--no-plots",
               "--nominal"])
    assert rc == 2 and "no positive gains" in capsys.readouterr().err
    # ... and --design-filter designs the building's own filter and the gains with it.
    fixed = _design_json(["--config", str(bad), "--out", str(tmp_path / "c"), "--design-filter"], capsys)
    want = yaml.safe_load(good.read_text())["/**"]["ros__parameters"]["specimen"]["filter"]["sos"]
    np.testing.assert_allclose(np.ravel(fixed["filter_design"]["sos"]), want, rtol=1e-9, atol=1e-12)
    # (to the optimiser's tolerance: the config holds the sections as printed decimals)
    assert fixed["gains"]["Ga"] == pytest.approx(ref["gains"]["Ga"], rel=1e-6)
    assert fixed["gains"]["ga"] == pytest.approx(ref["gains"]["ga"], rel=1e-6)
    assert "filter_design" not in ref


def test_design_filter_with_a_list_form_config_is_one_line(tmp_path, repo_root, capsys):
    rc = main(["design", "--config", str(repo_root / "config" / "sadek_10storey_3atmd.yaml"), "--out",
               str(tmp_path), "--design-filter", "--no-plots"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--design-filter: a config that lists its ATMDs designs each ATMD's filter" in err
    assert "Traceback" not in err


def test_the_h2_norm_of_an_undamped_loop_is_inf_and_no_scipy_warning_leaks(paper_config, tmp_path):
    import warnings

    from pcatmd_control.model.frequency_response import h2_norm, uncontrolled_case

    undamped = tmp_path / "undamped.yaml"
    undamped.write_text(paper_config.read_text().replace("[0.003, 0.003, 0.003]", "[0.0, 0.0, 0.0]", 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a LinAlgWarning would be printed with scipy's file path
        assert h2_norm(uncontrolled_case(load_specimen(undamped)), "disp") == math.inf
        assert math.isfinite(h2_norm(uncontrolled_case(load_specimen(paper_config)), "disp"))


def test_the_design_report_keeps_its_columns_apart_and_says_where_a_sweep_stopped(tmp_path):
    """On config/sadek_10storey.yaml the robustness table read "217401.0, 5.3719217401.0, 5.3719"
    (two cells run together), and "stable ranges" said "Ga: 0.0 .. inf %" where the sweep had
    stopped at 2000 % (the exact range above it: 0.0..4996.8)."""
    rc, out, err = _run("design", "--config", str(TALL1), "--out", str(tmp_path / "d"), "--no-plots")
    assert rc == 0, err
    row = next(ln for ln in out.splitlines() if ln.strip().startswith("Ga, ga"))
    # Three "Ga, ga" cells, each a pair of its own (the designed gains twice, the paper's last);
    # the gains themselves follow the design, so only the layout is pinned.
    cells = row.split()[2:]
    assert len(cells) == 6 and all(c.endswith(",") for c in cells[0::2]), row
    assert [float(c.rstrip(",")) for c in cells[0::2]] and cells[4:] == ["420.7,", "0.9026"], row
    ranges = out.split("stable ranges (% of the point, other gain fixed):")[1].splitlines()[1]
    # A sweep that stops at stability.MAX_PCT says ">2000", never "inf" (the designed gains of
    # this config no longer reach it, so the form is pinned, not the value).
    assert re.search(r"Ga: 0\.0 \.\. (\d+\.\d|>2000) %", ranges) and "inf" not in ranges, ranges
