"""The filter designer (pcatmd_control.filter.filter_design): the printed filter's shape, its reproduction
on the paper's frame, the phase/gain conditions of Sec. 4.4 on other buildings, and the design
model running the designed sections."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pcatmd_control.design.gain_design import phase_cost
from pcatmd_control.filter.filter_design import (
    PAPER_MODE_HZ,
    PAPER_MODE_PHASES_DEG,
    FilterDesignError,
    FilterSpec,
    design_filter,
    design_filter_for_building,
    filter_phase,
    filter_sections,
    paper_analog,
)
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.building import Damping, ShearBuilding
from pcatmd_control.model.complete_model import PAPER_GAINS

LITERAL = FilterSpec(phase_target_deg=0.0, next_phase_target_deg=-360.0)


def _warp(f_hz: float, dt: float) -> float:
    return 2.0 / dt * np.tan(np.pi * f_hz * dt)


def _sadek() -> ShearBuilding:
    from pcatmd_control.config.bundled_buildings import load_bundled_building

    return load_bundled_building("sadek_1997_10storey").building


def test_printed_filter_is_a_2nd_order_high_pass_times_a_5th_order_all_pole_low_pass():
    pa = paper_analog()
    assert pa.hp_hz == pytest.approx(1.4357, abs=1e-4)
    assert pa.shape.hp_damping == pytest.approx(0.2764, abs=1e-4)
    assert pa.shape.lp_order == 5
    assert pa.lp_cutoff_hz == pytest.approx(4.4860, abs=1e-4)
    # LP poles relative to the top pair: pair (1, ζ 0.078), pair (0.659, ζ 0.529), real 0.256.
    assert pa.shape.lp_pairs[0] == pytest.approx((1.0, 0.0780), abs=1e-4)
    assert pa.shape.lp_pairs[1] == pytest.approx((0.6587, 0.5286), abs=1e-4)
    assert pa.shape.lp_real == pytest.approx((0.2562,), abs=1e-4)
    # Mapped back with the bilinear transform, the shape gives the printed denominators exactly.
    sos = filter_sections(_warp(pa.hp_hz, 0.005), _warp(pa.lp_cutoff_hz, 0.005), pa.shape, 0.005, 1.429)
    assert sos[:, 3:] == pytest.approx(IirFilter.paper().sos[:, 3:], abs=1e-12)


def test_default_design_on_the_paper_frame_is_the_printed_filter(specimen):
    d = design_filter_for_building(specimen.system.building, specimen.dt)
    assert d.ok
    b, a = d.filter.transfer_function()
    b_p, a_p = IirFilter.paper().transfer_function()
    assert a == pytest.approx(a_p, rel=1e-9)
    # The numerator gain: unit section gains vs the printed b0 (6 digits over an LP(1) ~ 6e-6).
    assert b == pytest.approx(b_p, rel=5e-4)
    assert d.mode_phase_deg[:2] == pytest.approx(PAPER_MODE_PHASES_DEG, abs=1e-6)


def test_literal_zero_and_two_pi_targets_land_near_the_printed_cut_offs(specimen):
    d = design_filter_for_building(specimen.system.building, specimen.dt, LITERAL)
    pa = paper_analog()
    assert d.hp_hz == pytest.approx(pa.hp_hz, rel=0.005)         # 1.4332 vs 1.4357 Hz
    assert d.lp_cutoff_hz == pytest.approx(pa.lp_cutoff_hz, rel=0.05)  # 4.3353 vs 4.4860 Hz
    assert d.lp_cutoff_hz < pa.lp_cutoff_hz  # 8.6° more lag at mode 2 needs a lower LP
    h = d.filter.frequency_response(np.array(d.mode_frequencies_hz), specimen.dt)
    assert np.degrees(np.angle(h[:2])) == pytest.approx([0.0, 0.0], abs=1e-6)
    assert d.mode_phase_deg[1] == pytest.approx(-360.0, abs=1e-6)  # unwrapped: a full turn
    assert abs(h[2]) < 0.02                                        # mode 3 attenuated


def test_unwrapped_design_phase_equals_the_running_sections_response():
    d = design_filter_for_building(_sadek(), 0.005)
    f = np.linspace(0.01, 20.0, 4000)
    h = d.filter.frequency_response(f, 0.005)
    numeric = np.degrees(np.unwrap(np.angle(h)))
    # Anchor the numeric unwrap at low frequency, where the HP leads by just under 180°.
    numeric += 360.0 * np.round((180.0 - numeric[0]) / 360.0)
    pa = paper_analog()
    analog = np.degrees(filter_phase(f, _warp(d.hp_hz, 0.005), _warp(d.lp_cutoff_hz, 0.005), pa.shape, 0.005))
    assert analog == pytest.approx(numeric, abs=1e-6)


def test_design_model_filter_state_is_the_running_registers():
    d = design_filter_for_building(_sadek(), 0.005)
    ss = d.filter.state_space()
    rng = np.random.default_rng(1)
    z = np.zeros(len(ss.Bf))
    d.filter.reset()
    for x in rng.normal(size=500):
        y_ss = ss.Cf @ z + ss.Df * x
        y = d.filter.step(float(x))
        z = ss.Af @ z + ss.Bf * x
        # Both forms round differently; over 500 steps of poles near 0.998 that grows to ~1e-9
        # of the registers' size, so the tolerance is relative to the largest register.
        scale = max(1.0, float(np.max(np.abs(z))))
        assert y == pytest.approx(y_ss, rel=1e-9, abs=1e-9 * scale)
        assert d.filter.state == pytest.approx(z, rel=1e-9, abs=1e-9 * scale)


def test_tall_building_filter_meets_the_phase_and_gain_conditions():
    b = _sadek()
    d = design_filter_for_building(b, 0.005)
    assert d.ok and d.target_mode == 1
    assert d.mode_frequencies_hz[0] == pytest.approx(0.5004, abs=1e-4)
    assert d.mode_phase_deg[0] == pytest.approx(PAPER_MODE_PHASES_DEG[0], abs=1e-6)
    assert d.mode_phase_deg[1] == pytest.approx(PAPER_MODE_PHASES_DEG[1], abs=1e-6)
    assert max(d.mode_gain[2:]) < 0.01
    assert 0.5 < d.mode_gain[0] < 1.5
    assert d.max_pole_radius < 0.998
    # Cut-offs follow the building (0.50 Hz first mode), not the paper's 1.43 Hz frame.
    assert 0.5 < d.hp_hz < 0.7 and 1.0 < d.lp_cutoff_hz < 1.3
    assert any(line.startswith("  mode 10") for line in d.report_lines())


def test_cut_offs_scale_with_the_building_frequencies(specimen):
    b = specimen.system.building
    stiff = dataclasses.replace(b, storey_stiffnesses=tuple(4.0 * k for k in b.storey_stiffnesses))
    d1 = design_filter_for_building(b, 0.001)
    d2 = design_filter_for_building(stiff, 0.001)
    # Twice the frequencies: twice the cut-offs (to the bilinear warping at 1 ms).
    assert d2.hp_hz / d1.hp_hz == pytest.approx(2.0, rel=2e-3)
    assert d2.lp_cutoff_hz / d1.lp_cutoff_hz == pytest.approx(2.0, rel=2e-3)


def test_modes_too_close_for_the_paper_structure_are_refused_with_the_ratio():
    with pytest.raises(FilterDesignError, match=r"1\.60x apart.*2\.35x"):
        design_filter([1.0, 1.6, 2.5], 0.005)
    # The tall building's mode 2 has mode 3 only 1.62x above it.
    with pytest.raises(FilterDesignError, match=r"mode 3 \(2\.1512 Hz\).*mode 2"):
        design_filter_for_building(_sadek(), 0.005, FilterSpec(target_mode=2))


def test_bad_inputs_are_refused_naming_what_is_wrong():
    with pytest.raises(FilterDesignError, match="target_mode: mode 4 requested, the building has 3"):
        design_filter([1.0, 3.0, 5.0], 0.005, FilterSpec(target_mode=4))
    with pytest.raises(FilterDesignError, match="sample time must be > 0"):
        design_filter([1.0, 3.0], 0.0)
    with pytest.raises(FilterDesignError, match="too close to Nyquist"):
        design_filter([10.0, 30.0], 0.01)
    with pytest.raises(FilterDesignError, match="positive natural frequencies"):
        design_filter([float("nan"), 3.0], 0.005)
    with pytest.raises(FilterDesignError, match="pole at"):
        design_filter([0.01, 0.035], 0.005)  # corners so low the sections' poles hug |z| = 1
    with pytest.raises(ValueError, match="target_mode"):
        FilterSpec(target_mode=0)


def test_a_failed_check_is_reported_not_silently_passed():
    # Asking for the 3rd mode of the paper frame to be below 0.001 cannot be met.
    with pytest.raises(FilterDesignError, match=r"largest gain at modes 3\.\.3 = 0\.0169"):
        design_filter((*PAPER_MODE_HZ, 7.2740), 0.005, FilterSpec(max_higher_mode_gain=0.001))


def test_single_storey_building_gets_the_printed_lp_ratio_and_a_solved_hp():
    one = ShearBuilding((1000.0,), (4.0e5,), Damping("modal", (0.02,)))
    d = design_filter_for_building(one, 0.005)
    f1 = d.mode_frequencies_hz[0]
    assert d.mode_phase_deg[0] == pytest.approx(PAPER_MODE_PHASES_DEG[0], abs=1e-6)
    assert d.lp_cutoff_hz / f1 == pytest.approx(paper_analog().lp_cutoff_hz / PAPER_MODE_HZ[0], rel=2e-3)


def test_closed_loop_with_designed_filters_is_stable_at_the_paper_gains(specimen):
    J_printed = phase_cost(specimen, PAPER_GAINS)
    for spec, rel in ((FilterSpec(), 5e-4), (LITERAL, 0.01)):
        d = design_filter_for_building(specimen.system.building, specimen.dt, spec)
        s = dataclasses.replace(specimen, filter=d.filter)
        m = s.complete_model()
        assert m.spectral_radius(m.closed_loop(PAPER_GAINS)) < 1.0
        assert m.spectral_radius(m.sampled_closed_loop(PAPER_GAINS)) < 1.0
        # J of Sec. 4.5 at the paper's gains: 0.20565 printed; same with the reproduced filter,
        # 0.20632 with the literal 0/2π targets.
        assert phase_cost(s, PAPER_GAINS) == pytest.approx(J_printed, rel=rel)


def test_designed_filter_gives_the_printed_filters_el_centro_rms_reduction(specimen):
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.metrics import rl2
    from pcatmd_sim.plant.offline import simulate_all
    from pcatmd_sim.plant.sensor_noise import accelerometer_noise

    rec = load_record("el_centro", pga_gal=65.0, dt=specimen.dt)
    noise = accelerometer_noise(rec.accel.size, seed=0)
    cases = ("uncontrolled", "pca_atmd")

    def rl2_with(s):
        res = simulate_all(s, rec, PAPER_GAINS, None, noise, cases=cases)
        return rl2(res["pca_atmd"].roof_abs_accel, res["uncontrolled"].roof_abs_accel)

    printed = rl2_with(specimen)
    literal = dataclasses.replace(
        specimen, filter=design_filter_for_building(specimen.system.building, specimen.dt, LITERAL).filter)
    assert printed == pytest.approx(77.0, abs=0.1)        # README: 77.0 % at the paper's gains
    assert rl2_with(literal) == pytest.approx(printed, abs=1.0)  # 76.3 %
