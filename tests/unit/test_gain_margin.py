"""Exact stable intervals of a scaled gain (pcatmd_control.design.gain_margin): Nyquist crossings."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.design.gain_margin import (
    ScaledLoop,
    crossing_scales,
    scaled_loop,
    stable_intervals,
    stable_over,
)
from pcatmd_control.design.stability import stable_range
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains


def _rho(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _rotation(r: float, theta: float) -> np.ndarray:
    return r * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def narrow_window_loop() -> ScaledLoop:
    """A loop that is unstable only for s in a 0.04 % window below 1 (a lightly damped mode near
    z = -1 whose Nyquist loop just crosses the real axis), found by scanning the residue phase."""
    A = np.zeros((3, 3))
    A[:2, :2] = _rotation(0.999, np.pi - 0.02)
    A[2, 2] = -0.5
    phi = 3.8025
    return ScaledLoop(A, np.array([[1.0], [0.0], [1.0]]),
                      np.array([[1e-4 * np.cos(phi), 1e-4 * np.sin(phi), -0.5]]), 0.0)


def test_a_narrow_unstable_window_missed_by_a_dense_sweep_is_found():
    loop = narrow_window_loop()
    # A sweep of 201 points over [0, 1] sees a stable loop everywhere ...
    assert all(_rho(loop.closed(s)) < 1.0 for s in np.linspace(0.0, 1.0, 201))
    # ... but the loop is unstable between two crossings 0.04 % apart.
    ok, first_bad = stable_over(loop, 1.0)
    assert not ok
    (a, b), (c, _d) = stable_intervals(loop, 2.0)[:2]
    assert a == 0.0 and first_bad == pytest.approx(b, rel=1e-9)
    assert 0 < c - b < 1e-3
    assert _rho(loop.closed(0.5 * (b + c))) > 1.0
    assert _rho(loop.closed(b * (1 - 1e-6))) < 1.0 and _rho(loop.closed(c * (1 + 1e-6))) < 1.0


def test_crossing_scales_put_an_eigenvalue_on_the_unit_circle(specimen):
    model = specimen.complete_model()
    K = model.local_gain_matrix(PAPER_GAINS)
    for pattern in ([[True, True]], [[False, True]]):
        loop = scaled_loop(model.A, model.B, model.output_matrix(), model.output_feedthrough(), K,
                           np.array(pattern))
        s = crossing_scales(loop, s_max=30.0)
        assert s.size >= 1
        for c in s:
            assert np.min(np.abs(np.abs(np.linalg.eigvals(loop.closed(c))) - 1.0)) < 1e-7


def test_scaled_loop_at_s_is_the_closed_loop_with_the_scaled_gains(specimen):
    model = specimen.complete_model()
    K = model.local_gain_matrix(PAPER_GAINS)
    V, F = model.output_matrix(), model.output_feedthrough()
    for pattern, at in (([[True, True]], lambda s: PhaseGains(s * PAPER_GAINS.Ga, PAPER_GAINS.ga)),
                        ([[False, True]], lambda s: PhaseGains(PAPER_GAINS.Ga, s * PAPER_GAINS.ga))):
        loop = scaled_loop(model.A, model.B, V, F, K, np.array(pattern))
        for s in (0.0, 0.7, 1.0, 2.3):
            np.testing.assert_allclose(loop.closed(s), model.closed_loop(at(s)), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("gains", [PAPER_GAINS, PhaseGains(1471.6, 0.7007), PhaseGains(1000.0, 0.5)])
def test_exact_ranges_agree_with_a_fine_eigenvalue_sweep(specimen, gains):
    model = specimen.complete_model()
    for which in ("Ga", "ga"):
        r = stable_range(model, gains, which, max_pct=1000.0)
        assert r.method == "nyquist" and r.stable
        pct = np.linspace(0.0, 1000.0, 4001)
        make = ((lambda p: PhaseGains(gains.Ga * p / 100, gains.ga)) if which == "Ga"
                else (lambda p: PhaseGains(gains.Ga, gains.ga * p / 100)))
        stable = np.array([_rho(model.closed_loop(make(p))) < 1.0 for p in pct])
        inside = (pct >= r.lo_pct) & (pct < (r.hi_pct if np.isfinite(r.hi_pct) else np.inf))
        assert np.all(stable[inside])
        first_bad = pct[(pct > 100) & ~stable]
        if np.isfinite(r.hi_pct):
            assert first_bad[0] - 0.25 <= r.hi_pct < first_bad[0]
        # Ends to 1e-6 %: just inside stable, just outside not.
        if np.isfinite(r.hi_pct):
            assert _rho(model.closed_loop(make(r.hi_pct * (1 - 1e-8)))) < 1.0
            assert _rho(model.closed_loop(make(r.hi_pct * (1 + 1e-8)))) > 1.0


def test_unstable_point_has_no_range_and_two_row_patterns_are_refused(specimen):
    model = specimen.complete_model()
    r = stable_range(model, PhaseGains(5000.0, 0.9), "Ga")
    assert not r.stable and np.isnan(r.lo_pct) and np.isnan(r.hi_pct)
    K = np.ones((2, 4))
    with pytest.raises(PcatmdError, match="one row"):
        scaled_loop(np.eye(3) * 0.5, np.ones((3, 2)), np.ones((4, 3)), np.zeros((4, 2)), K,
                    np.ones((2, 4), dtype=bool))
