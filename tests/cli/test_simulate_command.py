"""`pcatmd simulate`, run in-process through the dispatcher."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_pcatmd as _run
from helpers.paths import TALL1, TALL2, TALL3
from pcatmd_control.config.specimen import gains_parameter_file_text
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.cli import main
from pcatmd_sim.plant.offline import CASES

CASE_FIELDS = ("peak_abs_accel", "rms_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m",
               "peak_command_force_N", "peak_motor_force_N", "peak_drift_m", "criteria")


def _json_run(capsys, *args: str) -> list[dict]:
    # The figures of every record, a failed run's too (two paper records trip the stroke
    # interlock with the default gains; tests/unit/test_interlock.py pins the failing exit).
    assert main(["simulate", *args, "--json", "--allow-limit-violations"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_has_every_case_and_field_in_si_units(capsys, tmp_path) -> None:
    out = _json_run(capsys, "--record", "el_centro", "--pga-gal", "65", "--gains", "paper",
                    "--out", str(tmp_path))
    assert len(out) == 1
    rec = out[0]
    assert rec["record"] == "el_centro"
    assert rec["pga_gal"] == pytest.approx(65.0, rel=1e-9)
    assert rec["substitute_for"] is None
    for case in CASES:
        assert set(CASE_FIELDS) <= set(rec[case]), case
        assert set(rec[case]["criteria"]) == {"J1", "J2", "J3", "J4", "J6", "J7", "J8", "J9"}
    assert rec["uncontrolled"]["RL1_pct"] == 0 and rec["uncontrolled"]["peak_stroke_m"] == 0
    pca = rec["pca_atmd"]
    # SI: the stroke is metres (a few cm), the force newtons, the accelerations m/s².
    assert 0.01 < pca["peak_stroke_m"] < 0.5
    assert pca["RL2_pct"] > 50 and pca["rms_abs_accel"] < rec["uncontrolled"]["rms_abs_accel"]
    assert rec["gains"]["Ga"] == PAPER_GAINS.Ga and rec["noise"]["seed"] == 0
    assert rec["paper_table5"]["RL2_pct"] == 80.1
    # Plots were written where asked.
    assert {p.split("/")[-1] for p in rec["plots"]} == {"roof_accel.png", "stroke.png", "force.png"}
    assert all((tmp_path / n).stat().st_size > 1000 for n in ("roof_accel.png", "stroke.png", "force.png"))


def test_noise_seed_repeats_and_no_noise_differs(capsys) -> None:
    a = _json_run(capsys, "--record", "el_centro", "--gains", "paper", "--no-plots", "--noise-seed", "4")
    b = _json_run(capsys, "--record", "el_centro", "--gains", "paper", "--no-plots", "--noise-seed", "4")
    c = _json_run(capsys, "--record", "el_centro", "--gains", "paper", "--no-plots", "--no-noise")
    assert a[0]["pca_atmd"] == b[0]["pca_atmd"]
    assert a[0]["pca_atmd"]["peak_command_force_N"] != c[0]["pca_atmd"]["peak_command_force_N"]
    assert c[0]["noise"]["seed"] is None
    # Noise does not reach the cases that do not measure.
    assert a[0]["passive"] == c[0]["passive"]


def test_gains_file_is_used(capsys, tmp_path) -> None:
    path = tmp_path / "gains.yaml"
    path.write_text(gains_parameter_file_text(PAPER_GAINS))
    a = _json_run(capsys, "--record", "el_centro", "--gains", str(path), "--no-plots")
    b = _json_run(capsys, "--record", "el_centro", "--gains", "paper", "--no-plots")
    assert a[0]["pca_atmd"] == b[0]["pca_atmd"]


def test_table_output_shows_paper_numbers_beside_ours(capsys) -> None:
    assert main(["simulate", "--record", "el_centro", "--gains", "paper", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "3.770" in text and "80.1" in text  # Table 5's El Centro row
    for case in CASES:
        assert case in text


def test_record_all_runs_seven_cases_marks_substitutes_and_averages(capsys) -> None:
    out = _json_run(capsys, "--record", "all", "--gains", "paper", "--no-plots", "--no-noise")
    assert [r["record"] for r in out] == ["el_centro", "kobe", "tap100", "kumamoto", "tcu109", "hwa048",
                                          "tap020"]
    assert [r["pga_gal"] for r in out] == pytest.approx([65, 55, 60, 60, 150, 100, 35], rel=1e-9)
    assert out[0]["substitute_for"] is None
    assert all(r["substitute_for"] for r in out[1:])
    assert np.mean([r["pca_atmd"]["RL2_pct"] for r in out]) > 50
    assert main(["simulate", "--record", "all", "--gains", "paper", "--no-plots", "--no-noise",
                 "--allow-limit-violations"]) == 0
    captured = capsys.readouterr()
    assert "average" in captured.out and "kobe*" in captured.out and "substitute for" in captured.out
    assert "7/7" in captured.err  # the progress bar


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--record", "no_such_quake"], "no_such_quake"),
        (["--pga-gal", "-5"], "--pga-gal"),
        (["--gains", "/nonexistent/gains.yaml"], "gains"),
        (["--noise-std", "-1"], "--noise-std"),
    ],
)
def test_bad_input_is_one_line_exit_2(capsys, args, needle) -> None:
    assert main(["simulate", *args, "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and needle in err[-1] and "Traceback" not in "\n".join(err)
    assert err[-1].startswith("pcatmd simulate: error:")


def test_duration_simulates_the_first_seconds_and_says_so(capsys) -> None:
    out = _json_run(capsys, "--record", "el_centro", "--gains", "paper", "--no-noise", "--duration", "3")
    rec = out[0]
    assert rec["played_duration_s"] == pytest.approx(3.0, abs=0.006)
    assert rec["record_duration_s"] > 50
    assert any("not comparable with the paper's Table 5" in w for w in rec["warnings"])
    assert main(["simulate", "--duration", "-1"]) == 2
    assert "--duration: must be a number of seconds in 0..1e+06" in capsys.readouterr().err


def test_an_unknown_option_points_at_the_subcommands_help(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["simulate", "--bogus", "1"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == "pcatmd simulate: error: unrecognized arguments: --bogus 1 (see pcatmd simulate --help)"


def test_per_floor_on_the_one_atmd_specimen_checks_its_limits(capsys, tmp_path) -> None:
    """--per-floor on a config with specimen.atmd.limits checks them (it said "the list form takes
    no limits"), and forces in kN keep their digits (30 N is 0.03 kN, not 0.03)."""
    from pathlib import Path

    paper = Path(__file__).resolve().parents[2] / "config" / "paper_specimen.yaml"
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(paper.read_text().replace("stroke_m: 0.2185", "stroke_m: 1.0e-9", 1))
    assert main(["simulate", "--per-floor", "--config", str(tiny), "--gains", "paper", "--no-noise",
                 "--duration", "5", "--allow-limit-violations", "--no-interlock"]) == 0
    out = capsys.readouterr().out
    assert "list form" not in out
    assert "pca_atmd (floor3): peak stroke" in out and "exceeds the specimen's limit 1e-07 cm" in out
    row = next(ln for ln in out.splitlines() if ln.startswith("el_centro    pca_atmd     floor3:"))
    assert "/ 0.2 /" in row  # the 200 N clamp in kN with its digits (not 0.20 or 0.00)


def test_the_case_table_says_roof_and_defines_j1_j2_j4(capsys) -> None:
    assert main(["simulate", "--gains", "paper", "--no-noise", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "peak and rms of the roof absolute acceleration" in out
    assert "J1 = peak inter-storey drift / uncontrolled peak drift; J2 = " in out
    assert "J4 = peak commanded" in out


def test_the_multi_table_says_its_force_is_the_command_and_gives_the_motor_force():
    """The several-ATMD table had a column "force kN" (and "peak force kN" per ATMD): the
    commanded u, 0.00 for the passive TMDs whose motors carry 5 kN; the one-ATMD table says
    "u cmd" and "motor". Now "u cmd" and every ATMD's peak motor force."""
    rc, out, _ = _run("simulate", "--config", str(TALL2), "--record", "el_centro", "--no-noise")
    assert rc == 0
    lines = out.splitlines()
    head = next(ln for ln in lines if ln.startswith("record ") and "roof pk" in ln)
    assert head.split()[-2:] == ["cmd", "drift"] and "u cmd" in head and " force " not in head
    assert "per ATMD (peak stroke cm / peak u cmd kN / RMS u cmd kN / peak motor force kN)" in out
    passive = next(ln for ln in lines if ln.split()[:2] == ["el_centro", "passive"] and "floor10:" in ln)
    motor = float(passive.split("floor10:")[1].split(";")[0].split("/")[3])
    assert motor > 1.0  # kN: the passive ATMD's virtual spring and damper


def test_the_paper_columns_are_not_shown_beside_another_specimen():
    """`simulate --config config/sadek_10storey.yaml` printed the 10-storey building's roof figures
    "| paper Table 5 (experiment)" 3.770 1.262 10.07 66.5 80.1 -- the 3-storey specimen's."""
    import json

    rc, out, _ = _run("simulate", "--config", str(TALL1), "--record", "el_centro", "--no-noise")
    assert rc == 0
    row = next(ln for ln in out.splitlines() if ln.startswith("el_centro "))
    assert "3.770" not in row and "80.1" not in row and row.rstrip().endswith("—")
    assert "not this one" in out.splitlines()[0]
    rc, out, _ = _run("simulate", "--config", str(TALL1), "--record", "el_centro", "--no-noise", "--json")
    assert json.loads(out)[0]["paper_table5"] is None
    rc, out, _ = _run("simulate", "--record", "el_centro", "--no-noise", "--json")
    assert json.loads(out)[0]["paper_table5"]["RL2_pct"] == 80.1


def test_a_specimen_without_limits_says_its_strokes_are_not_checked(tmp_path):
    """A config without limits: a 73 cm (one ATMD) or 1.7 m (two) stroke and 0.26-0.49 MN passed
    without a word; the configs' limits (the tall devices', the paper specimen's 21.85 cm, 200 N)
    flag their rows."""
    import json

    from pcatmd_sim.plant.metrics import NO_LIMITS, NO_LIMITS_MULTI

    bare = tmp_path / "bare.yaml"
    text = TALL1.read_text()
    bare.write_text(text[:text.index("        limits:")] + text[text.index("      filter:"):])
    rc, out, _ = _run("simulate", "--config", str(bare), "--record", "el_centro", "--no-noise", "--json",
                      "--duration", "10")
    assert rc == 0 and NO_LIMITS in json.loads(out)[0]["warnings"]
    rc, out, _ = _run("simulate", "--config", str(TALL2), "--record", "el_centro", "--no-noise", "--json")
    assert NO_LIMITS_MULTI not in json.loads(out)[0]["warnings"]
    rc, out, _ = _run("simulate", "--record", "el_centro", "--no-noise", "--json")
    assert NO_LIMITS not in json.loads(out)[0]["warnings"]


def test_the_multi_design_says_it_is_designing_before_it_starts(monkeypatch, capsys, tmp_path):
    """`simulate --config` with 10 ATMDs (one per floor) sat more than 5 minutes in the
    decentralised design without a line; now the command says what it is doing first."""
    monkeypatch.setenv("PCATMD_CACHE_DIR", str(tmp_path / "cache"))  # designs, not reads it back
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_control.design import gains as design_entry
    from pcatmd_control.errors import PcatmdError
    from pcatmd_sim.plant.run_inputs import resolve_gains

    def stop(_specimen, *_args, **_kwargs):
        raise PcatmdError("stopped by the test")

    monkeypatch.setattr(design_entry, "design_decentralised_gains", stop)
    with pytest.raises(PcatmdError):
        resolve_gains(load_specimen(TALL3), None)
    assert "designing the gains of the 3 ATMDs at once" in capsys.readouterr().err


def test_huge_pga_flags_stroke_and_motor_force_beyond_the_specimen(capsys):
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "1e9", "--no-plots")
    assert rc == 4  # a run beyond the specimen's limits is a failed run
    assert "warning (el_centro): pca_atmd: peak stroke" in out
    assert "exceeds the specimen's stroke limit 21.85 cm" in out
    assert "exceeds the specimen's motor force limit 200.0 N" in out and "!" in out
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "1e9", "--no-plots", "--json")
    v = {(x["case"], x["quantity"]) for x in json.loads(out)[0]["limit_violations"]}
    assert ("pca_atmd", "stroke") in v and ("pca_atmd", "motor_force") in v
    rc, out, _ = _run("simulate", "--gains", "paper", "--no-plots", "--json")  # El Centro 65 gal: within
    assert json.loads(out)[0]["limit_violations"] == []
