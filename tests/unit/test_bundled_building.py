"""The bundled Sadek et al. (1997) 10-storey building: its numbers, its provenance check and the
one-ATMD config built on it."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.config.bundled_buildings import bundled_building_names, load_bundled_building
from pcatmd_control.config.generated_configs import tall_devices
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.design.placement import place_atmds
from pcatmd_control.errors import ConfigError
from pcatmd_control.filter.filter_design import design_filter_for_building

NAME = "sadek_1997_10storey"


@pytest.fixture(scope="module")
def sadek():
    return load_bundled_building(NAME)


def test_numbers_are_the_source_units_converted_to_si(sadek):
    data = sadek.data
    assert data["floor_masses_t"][0] == 179 and data["floor_masses_t"][-1] == 98
    assert data["storey_stiffness_MN_per_m"][0] == 62.47 and data["storey_stiffness_MN_per_m"][-1] == 34.31
    b = sadek.building
    assert b.n_floors == 10
    assert b.floor_masses == pytest.approx([1e3 * m for m in data["floor_masses_t"]], rel=1e-15)
    k_si = [1e6 * k for k in data["storey_stiffness_MN_per_m"]]
    assert b.storey_stiffnesses == pytest.approx(k_si, rel=1e-15)
    assert b.damping.kind == "modal" and b.damping.ratios == (0.05,)


def test_computed_frequencies_are_the_ones_recorded_in_the_provenance(sadek):
    check = sadek.provenance["verification"]
    f = sadek.building.natural_frequencies_hz()
    assert f == pytest.approx(check["computed_frequencies_hz"], abs=5e-5)
    assert 1.0 / f == pytest.approx(check["computed_periods_s"], abs=5e-5)
    assert sadek.building.modal_participation_pct() == pytest.approx(
        check["computed_modal_mass_participation_pct"], abs=5e-3)
    assert 1.0 / f[0] == pytest.approx(2.0, abs=0.002)  # T1 = 1.9985 s
    assert check["total_mass_t"] == sum(sadek.data["floor_masses_t"])


def test_provenance_names_the_source_and_what_is_not_checked(sadek):
    p = sadek.provenance
    assert "Sadek" in p["citation"] and "617-635" in p["citation"] and "1997" in p["citation"]
    for key in ("where_printed", "values_taken_from", "unit_conversion", "damping_model", "open_check"):
        assert p[key]


def test_unknown_building_is_refused_naming_the_known_ones():
    assert NAME in bundled_building_names()
    with pytest.raises(ConfigError, match="not bundled .*sadek_1997_10storey"):
        load_bundled_building("burj")


def test_one_atmd_config_is_the_bundled_building_with_a_placed_tuned_atmd(sadek, repo_root):
    s = load_specimen(repo_root / "config" / "sadek_10storey.yaml")
    b = sadek.building
    assert s.system.building.floor_masses == b.floor_masses
    assert s.system.building.storey_stiffnesses == b.storey_stiffnesses
    assert s.system.building.damping.ratios == (0.05,)
    (expected,) = tall_devices(b, place_atmds(b, 1))
    got = s.atmd
    assert got.floor == expected.floor == 10
    for name in ("slider_mass", "inertial_mass", "stiffness", "damping"):
        assert getattr(got, name) == pytest.approx(getattr(expected, name), rel=1e-12)
    # The file's filter is the designer's for this building (regenerate the file if this fails).
    assert s.filter.sos == pytest.approx(design_filter_for_building(b, s.dt).filter.sos, rel=1e-12)


def test_one_atmd_tall_specimen_designs_stable_gains_that_cut_el_centro_rms(repo_root):
    from pcatmd_control.design.gain_design import design_phase_gains
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.metrics import rl2
    from pcatmd_sim.plant.offline import simulate_all

    s = load_specimen(repo_root / "config" / "sadek_10storey.yaml")
    d = design_phase_gains(s)
    # Held by the config's force limit (design.response_limits), not an interior minimum of J.
    assert d.margin_reason.startswith("constraint decided: RMS motor force floor10")
    assert d.spectral_radius < 0.9999
    rec = load_record("el_centro", pga_gal=65.0, dt=s.dt)
    res = simulate_all(s, rec, d.gains, None, None, cases=("uncontrolled", "passive", "pca_atmd"))
    unc = res["uncontrolled"].roof_abs_accel
    pca, passive = rl2(res["pca_atmd"].roof_abs_accel, unc), rl2(res["passive"].roof_abs_accel, unc)
    # Measured: 20.0 % vs 10.7 % (the frame already has 5 % damping).
    assert pca > passive + 5.0
    assert np.isfinite(res["pca_atmd"].stroke).all()


def test_lqr_baseline_solves_on_the_tall_building_and_is_unchanged_on_the_paper_frame(repo_root, specimen):
    from pcatmd_control.design.gain_design import structure_state_weight
    from pcatmd_control.design.lqr import lqr_gain
    from scipy.linalg import solve_discrete_are

    tall = load_specimen(repo_root / "config" / "sadek_10storey.yaml")
    sm = tall.structure_model()
    # q_scale 10^5.5 made scipy's ordered QZ fail on this building before the input scaling.
    K = lqr_gain(tall, 10.0**5.5, sm)
    assert np.max(np.abs(np.linalg.eigvals(sm.discrete.Ad - sm.discrete.Bd @ K))) < 1.0
    sm_p = specimen.structure_model()
    A, B = sm_p.discrete.Ad, sm_p.discrete.Bd
    R = specimen.design.control_weight_R * np.eye(1)
    P = solve_discrete_are(A, B, structure_state_weight(specimen, sm_p), R)
    plain = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    assert lqr_gain(specimen, 1.0, sm_p) == pytest.approx(plain, rel=1e-8)
