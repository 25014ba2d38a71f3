"""RL1/RL2 (Eqs. 19-20) and the benchmark-style normalised criteria."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_pcatmd as _run
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.plant.metrics import (
    G,
    building_weight,
    case_metrics,
    record_metrics,
    rl1,
    rl2,
    worst_over_records,
)
from pcatmd_sim.plant.offline import simulate_all
from scipy import signal

SIG = np.sin(np.linspace(0, 20, 400)) * np.exp(-np.linspace(0, 2, 400))


def test_identical_signals_reduce_nothing() -> None:
    assert rl1(SIG, SIG) == 0.0
    assert rl2(SIG, SIG) == 0.0


def test_zero_controlled_signal_is_a_100_percent_reduction() -> None:
    assert rl1(np.zeros_like(SIG), SIG) == 100.0
    assert rl2(np.zeros_like(SIG), SIG) == 100.0


def test_halved_signal_is_50_percent_and_rl2_is_the_rms_ratio() -> None:
    assert rl1(0.5 * SIG, SIG) == pytest.approx(50.0, abs=1e-12)
    assert rl2(-0.5 * SIG, SIG) == pytest.approx(50.0, abs=1e-12)
    c = SIG * np.linspace(0, 1, SIG.size)
    rms_ratio = np.sqrt(np.mean(c**2)) / np.sqrt(np.mean(SIG**2))
    assert rl2(c, SIG) == pytest.approx((1 - rms_ratio) * 100, rel=1e-12)
    # A larger controlled peak is a negative reduction, not clipped.
    assert rl1(2 * SIG, SIG) == pytest.approx(-100.0)


def test_rl1_takes_the_peak_of_either_sign() -> None:
    # Eq. 19's max|.|: a controlled response whose largest excursion is negative is measured by it.
    assert rl1(-0.5 * SIG, SIG) == pytest.approx(50.0, abs=1e-12)
    assert rl1(0.5 * SIG, -SIG) == pytest.approx(50.0, abs=1e-12)


def test_zero_uncontrolled_or_nan_is_refused() -> None:
    with pytest.raises(PcatmdError, match="uncontrolled"):
        rl1(SIG, np.zeros_like(SIG))
    with pytest.raises(PcatmdError, match="uncontrolled"):
        rl2(SIG, np.zeros_like(SIG))
    bad = SIG.copy()
    bad[3] = np.nan
    with pytest.raises(PcatmdError, match="NaN"):
        rl1(bad, SIG)
    with pytest.raises(PcatmdError, match="NaN"):
        rl2(SIG, bad)
    with pytest.raises(PcatmdError, match="same record"):
        rl2(SIG[:-1], SIG)


def _responses(specimen):
    rng = np.random.default_rng(2)
    b, a = signal.butter(2, [0.5, 10.0], btype="band", fs=200.0)
    xg = signal.lfilter(b, a, rng.normal(0, 1, 3000))
    xg *= 0.65 / np.max(np.abs(xg))
    return simulate_all(specimen, xg, PAPER_GAINS, None)


def test_criteria_are_normalised_by_the_uncontrolled_case_and_the_weight(specimen) -> None:
    res = _responses(specimen)
    W = building_weight(specimen)
    assert abs(W - G * (16.97 + 12.95 + 33.93 + 1.40)) < 1e-9
    m = record_metrics(res, W)
    unc = m["uncontrolled"]
    assert unc.RL1_pct == 0 and unc.RL2_pct == 0
    for key in ("J1", "J2", "J6", "J7"):
        assert unc.criteria[key] == pytest.approx(1.0)
    assert unc.criteria["J3"] == 0 and unc.criteria["J4"] == 0
    pca = m["pca_atmd"]
    r = res["pca_atmd"]
    assert pca.criteria["J4"] == pytest.approx(np.max(np.abs(r.force)) / W)
    assert pca.criteria["J3"] == pytest.approx(pca.peak_stroke_m / unc.peak_roof_disp_m)
    assert pca.peak_drift_m == pytest.approx(np.max(np.abs(r.drift)))
    assert pca.RL2_pct == pytest.approx(100 * (1 - pca.rms_abs_accel / unc.rms_abs_accel))
    # The controlled structure drifts and accelerates less than the locked one.
    assert pca.criteria["J6"] < 1 and pca.criteria["J7"] < 1
    worst = worst_over_records([m, m], "pca_atmd")
    assert worst == pca.criteria


def test_case_metrics_refuses_zero_reference_and_bad_weight(specimen) -> None:
    res = _responses(specimen)
    with pytest.raises(PcatmdError, match="weight_N"):
        case_metrics(res["passive"], res["uncontrolled"], 0.0)
    zero = res["uncontrolled"].__class__(**{
        **res["uncontrolled"].__dict__,
        "roof_abs_accel": np.zeros(3000),
    })
    with pytest.raises(PcatmdError, match="zero"):
        case_metrics(res["passive"], zero, 600.0)
    with pytest.raises(PcatmdError, match="uncontrolled case"):
        record_metrics({"passive": res["passive"]}, 600.0)


def test_rl2_of_runs_of_different_lengths_names_the_sample_counts_not_array_shapes() -> None:
    with pytest.raises(PcatmdError) as err:
        rl2(np.ones(2204), np.ones(1555))
    msg = str(err.value)
    assert "2204 samples" in msg and "uncontrolled 1555" in msg and "(" + "2204," not in msg


def test_an_atmd_heavier_than_a_quarter_of_the_building_is_warned(paper_config, tmp_path):
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_sim.plant.metrics import mass_ratio_warning

    assert mass_ratio_warning(load_specimen(paper_config).system) is None  # 5.13 kg on 63.85 kg
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text(paper_config.read_text().replace("slider_mass_kg: 1.40 ", "slider_mass_kg: 1000.0 ", 1))
    line = mass_ratio_warning(load_specimen(heavy).system)
    assert line.startswith("the ATMDs' moving mass md + mi = 1004 kg is 1572 % of the building's 63.85 kg")


def test_no_reduction_ratio_against_an_essentially_zero_reference():
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "0.0001", "--no-plots", "--json")
    obj = json.loads(out)[0]
    assert rc == 0 and obj["pca_atmd"]["RL1_pct"] is None and obj["pca_atmd"]["RL2_pct"] is None
    assert any("RL1/RL2 not computed" in w for w in obj["warnings"])
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "0.0001", "--no-plots")
    row = next(ln for ln in out.splitlines() if ln.startswith("el_centro  "))
    assert "—" in row and "-17" not in row
