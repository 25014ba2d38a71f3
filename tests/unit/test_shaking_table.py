"""The simulated shaking table (pure plant object)."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.errors import PcatmdError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.law.phase_control import PhaseControlLaw
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.plant import offline
from pcatmd_sim.plant.shaking_table import ENCODER_RESOLUTION_M, Friction, ShakingTablePlant


def _record(n: int = 1200, dt: float = 0.005) -> np.ndarray:
    t = np.arange(n) * dt
    # A decaying 1.43 Hz burst near the first mode plus a little broadband content (m/s²).
    rng = np.random.default_rng(7)
    return 0.6 * np.sin(2 * np.pi * 1.43 * t) * np.exp(-0.3 * t) + 0.05 * rng.normal(size=n)


def _run_pca(plant: ShakingTablePlant, specimen, gains=PAPER_GAINS):
    filt = IirFilter(specimen.filter.sos)
    law = PhaseControlLaw(gains)
    acc, stroke, force = [], [], []
    while not plant.done:
        s = plant.sample()
        u, _ = law.force(s.rel_velocity, filt.step(s.measured_accel))
        acc.append(s.floor_abs_accel[-1])
        stroke.append(s.true_stroke)
        force.append(u)
        plant.advance(u)
    return np.array(acc), np.array(stroke), np.array(force)


def test_force_mode_equals_offline_stepwise(specimen):
    xg = _record()
    acc, stroke, force = _run_pca(ShakingTablePlant(specimen, xg, "pca_atmd"), specimen)
    ref = offline.simulate_stepwise(specimen, xg, "pca_atmd", PAPER_GAINS)
    np.testing.assert_allclose(acc, ref.roof_abs_accel, rtol=1e-12, atol=1e-12 * np.max(abs(acc)))
    np.testing.assert_allclose(stroke, ref.stroke[:, 0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(force, ref.force[:, 0], rtol=1e-12, atol=1e-12)


def test_uncontrolled_is_the_locked_frame_of_the_offline_simulator(specimen):
    xg = _record()
    plant = ShakingTablePlant(specimen, xg, "uncontrolled")
    acc = []
    while not plant.done:
        s = plant.sample()
        assert s.stroke == 0.0
        acc.append(s.floor_abs_accel)
        plant.advance(123.0)  # ignored: the slider is locked
    ref = offline.simulate_stepwise(specimen, xg, "uncontrolled")
    np.testing.assert_allclose(np.array(acc), ref.floor_abs_accel, rtol=1e-12, atol=1e-13)


def test_friction_dissipates_and_quantisation_is_one_count(specimen):
    xg = _record()
    free = ShakingTablePlant(specimen, xg, "passive")
    fric = ShakingTablePlant(specimen, xg, "passive", friction=Friction(2.0, 5.0), quantize=True)
    peak_free = peak_fric = 0.0
    while not free.done:
        a, b = free.sample(), fric.sample()
        peak_free = max(peak_free, abs(a.true_stroke))
        peak_fric = max(peak_fric, abs(b.true_stroke))
        assert abs(b.stroke - b.true_stroke) <= ENCODER_RESOLUTION_M / 2 + 1e-15
        assert abs(round(b.stroke / ENCODER_RESOLUTION_M) * ENCODER_RESOLUTION_M - b.stroke) < 1e-15
        free.advance(0.0)
        fric.advance(0.0)
    assert peak_fric < peak_free


def test_servo_velocity_loop_tracks_the_predicted_reference(specimen):
    """Servo mode: predictor-made references are tracked (Fig. 15 reports a 0.010 m/s maximum
    error) and the controlled roof response comes out close to force mode's."""
    from pcatmd_control.law.velocity_predictor import VelocityPredictor

    xg = 0.3 * _record()  # peak relative velocity ≈ 0.6 m/s, El Centro at 65 gal's order
    acc_force, stroke_force, _ = _run_pca(ShakingTablePlant(specimen, xg, "pca_atmd"), specimen)
    plant = ShakingTablePlant(specimen, xg, "pca_atmd", actuator="servo_velocity")
    filt = IirFilter(specimen.filter.sos)
    law = PhaseControlLaw(PAPER_GAINS)
    pred = VelocityPredictor(specimen.atmd, specimen.dt)
    v_ref_prev, err, acc = 0.0, [], []
    while not plant.done:
        s = plant.sample()
        err.append(v_ref_prev - s.true_rel_velocity)
        acc.append(s.floor_abs_accel[-1])
        u, _ = law.force(s.rel_velocity, filt.step(s.measured_accel))
        v_ref_prev = pred.step(s.stroke, u, s.measured_accel, s.rel_velocity)
        plant.advance(v_ref_prev)
    assert np.max(np.abs(err)) < 0.010
    assert np.max(np.abs(err)) < 0.01 * np.max(np.abs(np.diff(stroke_force))) / specimen.dt
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    assert rms(acc) == pytest.approx(rms(acc_force), rel=0.15)


def test_bad_inputs_name_the_field(specimen):
    with pytest.raises(PcatmdError, match="case"):
        ShakingTablePlant(specimen, _record(10), "lqr")
    with pytest.raises(PcatmdError, match="ground_accel"):
        ShakingTablePlant(specimen, np.array([0.0, np.nan]))
    plant = ShakingTablePlant(specimen, _record(2))
    with pytest.raises(PcatmdError, match="command"):
        plant.advance(float("nan"))
