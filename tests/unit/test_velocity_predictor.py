"""The reference-velocity predictor (Eqs. 16-18, Fig. 8)."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.errors import ConfigError
from pcatmd_control.law.velocity_predictor import VelocityPredictor, atmd_relative_model
from pcatmd_control.model.building import Atmd
from scipy.signal import cont2discrete


def test_discretisation_equals_scipy_zoh_of_eq17(specimen):
    pred = VelocityPredictor(specimen.atmd, specimen.dt)
    c = atmd_relative_model(specimen.atmd)
    Ad, Bd, *_ = cont2discrete((c.A, np.hstack([c.B, c.E]), np.eye(2), np.zeros((2, 2))), specimen.dt, "zoh")
    np.testing.assert_allclose(pred.discrete.Ad, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(pred.discrete.Bd, Bd[:, :1], rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(pred.discrete.Ed, Bd[:, 1:], rtol=1e-12, atol=1e-16)


def test_free_slider_integrates_newton_exactly():
    # kd = cd = 0 (the paper's Bd = A^-1(Ad - I)B would divide by zero here):
    # (md + mi)·dv = -(u + md·a)·dt.
    atmd = Atmd(floor=1, slider_mass=1.4, inertial_mass=3.73, stiffness=0.0, damping=0.0)
    pred = VelocityPredictor(atmd, 0.005)
    s, v = pred.predict(0.01, 0.2, u=3.0, floor_accel=-1.5)
    dv = -(3.0 + 1.4 * -1.5) / 5.13 * 0.005
    assert v == pytest.approx(0.2 + dv, rel=1e-13)
    assert s == pytest.approx(0.01 + 0.2 * 0.005 + 0.5 * dv * 0.005, rel=1e-12)


def test_corrector_uses_measured_stroke_and_own_previous_velocity(specimen):
    pred = VelocityPredictor(specimen.atmd, specimen.dt)
    v1 = pred.step(stroke=0.0, u=10.0, floor_accel=0.0, measured_velocity=0.05)
    assert v1 == pytest.approx(pred.predict(0.0, 0.05, 10.0, 0.0)[1])
    # Second step: velocity state is the previous prediction (not the measured one, ignored),
    # stroke is the measurement.
    v2 = pred.step(stroke=0.003, u=-5.0, floor_accel=0.4, measured_velocity=99.0)
    assert v2 == pytest.approx(pred.predict(0.003, v1, -5.0, 0.4)[1])
    pred.reset()
    v3 = pred.step(stroke=0.0, u=0.0, floor_accel=0.0, measured_velocity=0.1)
    assert v3 == pytest.approx(pred.predict(0.0, 0.1, 0.0, 0.0)[1])


def test_predictor_tracks_the_exact_sdof_response(specimen):
    """Driven by the exact held inputs, the predictor with the stroke corrector reproduces the
    SDOF of Eq. 16 sample by sample (no drift)."""
    pred = VelocityPredictor(specimen.atmd, specimen.dt)
    rng = np.random.default_rng(1)
    z = np.zeros(2)
    d = pred.discrete
    for _ in range(500):
        u, a = rng.normal(0, 20), rng.normal(0, 1)
        v_ref = pred.step(z[0], u, a, measured_velocity=z[1])
        z = d.Ad @ z + d.Bd[:, 0] * u + d.Ed[:, 0] * a
        assert v_ref == pytest.approx(z[1], rel=1e-9, abs=1e-12)


def test_bad_sample_time_is_refused(specimen):
    with pytest.raises(ConfigError, match="sample_time_s"):
        VelocityPredictor(specimen.atmd, 0.0)
