"""FRFs, H2 norms, ATMD phase, H2-matched LQR and stability sweeps (Figs. 10-14)."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.design.lqr import lqr_gain, matched_lqr
from pcatmd_control.design.stability import CompanionFilter, stable_range
from pcatmd_control.model.complete_model import PAPER_GAINS, CompleteModel, PhaseGains
from pcatmd_control.model.frequency_response import (
    all_cases,
    atmd_phase_deg,
    frf,
    h2_norm,
    pca_case,
    peak,
    response_table,
    uncontrolled_case,
)


def test_frf_equals_direct_resolvent_and_h2_equals_impulse_energy(specimen):
    case = pca_case(specimen, PAPER_GAINS)
    f = np.array([0.7, 1.429, 5.054])
    z = np.exp(1j * 2 * np.pi * f * specimen.dt)
    n = case.A.shape[0]
    direct = [case.C_acc @ np.linalg.solve(zk * np.eye(n) - case.A, case.E[:, 0]) for zk in z]
    np.testing.assert_allclose(frf(case, f, "acc"), direct, rtol=1e-8)
    x, total = case.E[:, 0].copy(), 0.0
    for _ in range(40000):  # ρ ≈ 0.9993: 40000 steps leave e^-56 of the energy
        total += (case.C_acc @ x) ** 2
        x = case.A @ x
    assert h2_norm(case, "acc") == pytest.approx(np.sqrt(total), rel=1e-6)


def test_uncontrolled_static_and_rigid_limits(specimen):
    case = uncontrolled_case(specimen)
    b = specimen.system.with_atmds_locked()
    # Static: ks x = -ms 1 ẍ_g (top floor first); absolute acceleration -> 1 (rides with the table).
    x_static = np.linalg.solve(b.stiffness_matrix(), -b.mass_matrix() @ np.ones(b.n_floors))
    assert frf(case, np.array([0.005]), "disp")[0].real == pytest.approx(x_static[0], rel=1e-3)
    assert abs(frf(case, np.array([0.005]), "acc")[0]) == pytest.approx(1.0, rel=1e-3)
    # Resonance of the locked frame: below the bare 1.429 Hz by the slider's added mass.
    _, f_peak = peak(case, "acc")
    assert 1.38 < f_peak < specimen.system.building.natural_frequencies_hz()[0]


def test_control_cases_are_ordered_and_lqr_matches_pca_h2(specimen):
    lqr = matched_lqr(specimen, PAPER_GAINS)
    assert lqr.h2 == pytest.approx(lqr.h2_target, rel=1e-6)
    table = response_table(all_cases(specimen, PAPER_GAINS, lqr.K))
    assert table["uncontrolled"]["peak_acc"] > table["passive"]["peak_acc"] > table["pca"]["peak_acc"]
    assert table["uncontrolled"]["h2_acc"] > table["passive"]["h2_acc"] > table["pca"]["h2_acc"]
    assert table["lqr"]["h2_acc"] == pytest.approx(table["pca"]["h2_acc"], rel=1e-6)
    # More structural weight -> a stiffer full-state controller -> less roof displacement.
    from pcatmd_control.model.frequency_response import lqr_case

    assert h2_norm(lqr_case(specimen, lqr_gain(specimen, 10.0)), "disp") < \
        h2_norm(lqr_case(specimen, lqr_gain(specimen, 0.1)), "disp")


def test_pca_atmd_lags_its_floor_by_about_90_deg_at_first_mode(specimen):
    f1 = specimen.system.building.natural_frequencies_hz()[0]
    phase = atmd_phase_deg(pca_case(specimen, PAPER_GAINS), np.array([f1]))[0]
    assert -105 < phase < -75


def test_stable_range_at_paper_gains_near_paper_figs_13_14(specimen):
    model = specimen.complete_model()
    r_Ga = stable_range(model, PAPER_GAINS, "Ga")
    r_ga = stable_range(model, PAPER_GAINS, "ga")
    assert r_Ga.lo_pct == 0.0 and r_ga.lo_pct == 0.0
    assert 460 < r_Ga.hi_pct < 500  # paper: 480 %
    assert 125 < r_ga.hi_pct < 160  # paper: 150 % (sections give ≈136 %, see docs/design.md)
    # The boundary is found by bisection: just inside stable, just outside not.
    for r, make in ((r_Ga, lambda p: PhaseGains(PAPER_GAINS.Ga * p / 100, PAPER_GAINS.ga)),
                    (r_ga, lambda p: PhaseGains(PAPER_GAINS.Ga, PAPER_GAINS.ga * p / 100))):
        assert model.spectral_radius(model.closed_loop(make(r.hi_pct - 0.01))) < 1.0
        assert model.spectral_radius(model.closed_loop(make(r.hi_pct + 0.01))) > 1.0


def test_companion_form_filter_gives_the_148_percent_ga_range(specimen):
    b, a = specimen.filter.transfer_function()
    a8 = np.round(a, 8)  # REFERENCE §3's 8-decimal direct form
    model = CompleteModel.build(specimen.structure_model(), (CompanionFilter(b, a8),))
    r = stable_range(model, PAPER_GAINS, "ga")
    assert 140 < r.hi_pct < 155
