"""The general discrete-time static output-feedback optimiser (Appendix, Eqs. A7-A11)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from pcatmd_control.config.specimen import DesignWeights, Specimen
from pcatmd_control.design.gain_design import NEUTRAL_GAINS, design_phase_gains, design_problem
from pcatmd_control.design.output_feedback import (
    Margin,
    OutputFeedbackProblem,
    discrete_damping_ratios,
    optimise_output_feedback,
)
from pcatmd_control.errors import ConfigError, UnstableError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.building import Atmd, BuildingWithAtmds, Damping, ShearBuilding
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains


def random_problem(seed: int = 3, n: int = 6, m: int = 2, p: int = 3) -> OutputFeedbackProblem:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= 0.7 / np.max(np.abs(np.linalg.eigvals(A)))  # stable open loop, so G = 0 is a valid start
    B = 0.2 * rng.normal(size=(n, m))
    V = rng.normal(size=(p, n))
    Mq = rng.normal(size=(n, n))
    E = rng.normal(size=(n, 1))
    return OutputFeedbackProblem(A, B, V, Mq @ Mq.T, np.diag([0.5, 2.0]), E @ E.T)


def central_difference_gradient(problem: OutputFeedbackProblem, G: np.ndarray,
                                rel: float = 1e-6) -> np.ndarray:
    out = np.zeros_like(G)
    for idx in np.ndindex(G.shape):
        h = rel * max(abs(G[idx]), 1.0)
        Gp, Gm = G.copy(), G.copy()
        Gp[idx] += h
        Gm[idx] -= h
        out[idx] = (problem.cost(Gp) - problem.cost(Gm)) / (2 * h)
    return out


def test_lyapunov_residuals_vanish_and_J_is_trace_of_both_forms():
    prob = random_problem()
    G = 0.01 * np.ones(prob.gain_shape)
    ev = prob.evaluate(G)
    Acl = prob.closed_loop(G)
    K = G @ prob.V
    Qbar = prob.Q + K.T @ prob.R @ K
    assert np.linalg.norm(Acl.T @ ev.H @ Acl - ev.H + Qbar) < 1e-10 * np.linalg.norm(Qbar)
    assert np.linalg.norm(Acl @ ev.L @ Acl.T - ev.L + prob.Z0) < 1e-10 * np.linalg.norm(prob.Z0)
    # tr(H Z0) = tr(Qbar L): the two adjoint expressions of the same cost.
    assert pytest.approx(np.trace(Qbar @ ev.L), rel=1e-9) == ev.J
    # J also equals the summed cost of the impulse response from z0 = E (Z0 = E Eᵀ, rank 1).
    w, U = np.linalg.eigh(prob.Z0)
    z = U[:, -1] * np.sqrt(w[-1])
    total = 0.0
    for _ in range(3000):
        u = K @ z
        total += z @ prob.Q @ z + u @ prob.R @ u
        z = Acl @ z
    assert total == pytest.approx(ev.J, rel=1e-8)


def test_gradient_matches_finite_differences_general_system():
    prob = random_problem()
    G = 0.2 * np.array([[0.05, -0.02, 0.03], [0.01, 0.04, -0.03]])
    ev = prob.evaluate(G)
    fd = central_difference_gradient(prob, G)
    np.testing.assert_allclose(ev.grad, fd, rtol=1e-5, atol=1e-8 * np.abs(fd).max())


def test_gradient_matches_finite_differences_paper_model(specimen):
    model = specimen.complete_model()
    prob = design_problem(specimen, model, margin=Margin())
    G = model.phase_gain_matrix(PAPER_GAINS)
    ev = prob.evaluate(G)
    fd = central_difference_gradient(prob, G, rel=1e-5)
    np.testing.assert_allclose(ev.grad, fd, rtol=1e-4)


def test_general_optimiser_reaches_stationary_point_and_beats_start():
    prob = random_problem()
    res = optimise_output_feedback(prob, np.zeros(prob.gain_shape))
    assert res.J_start > res.J
    assert not res.margin_active
    assert res.grad_norm < 1e-6 * res.J
    assert res.spectral_radius < 1


def test_every_iterate_is_schur_stable_and_inside_the_margin(specimen):
    model = specimen.complete_model()
    prob = design_problem(specimen, model)
    seen: list[float] = []
    res = optimise_output_feedback(prob, model.phase_gain_matrix(NEUTRAL_GAINS),
                                   callback=lambda G, J: seen.append(J))
    assert len(seen) == len(res.history) > 5
    for G in res.history:
        rho = model.spectral_radius(model.A + model.B @ G @ model.output_matrix())
        assert rho < specimen.design.max_spectral_radius
    # Accepted iterates only ever decrease J (Armijo line search).
    assert all(b <= a for a, b in itertools.pairwise(seen))


def test_nominal_design_converges_from_paper_and_neutral_start_to_same_J(specimen):
    from_neutral = design_phase_gains(specimen, NEUTRAL_GAINS, robust=False)
    from_paper = design_phase_gains(specimen, PAPER_GAINS, robust=False)
    assert from_neutral.cost_J == pytest.approx(from_paper.cost_J, rel=1e-6)
    assert from_neutral.cost_J <= from_neutral.cost_J_paper_gains
    for d in (from_neutral, from_paper):
        assert not d.margin_active, d.margin_reason
        assert d.rel_grad < 1e-5
    assert from_neutral.gains.Ga == pytest.approx(from_paper.gains.Ga, rel=1e-3)
    assert from_neutral.gains.ga == pytest.approx(from_paper.gains.ga, rel=1e-4)


def test_no_point_of_a_grid_around_the_nominal_optimum_has_lower_J(specimen):
    d = design_phase_gains(specimen, robust=False)
    model = specimen.complete_model()
    prob = design_problem(specimen, model)
    G1, G2 = d.G[0]
    for a in np.linspace(0.9, 1.1, 7):
        for b in np.linspace(0.99, 1.01, 7):
            J = prob.cost(np.array([[G1 * a, G2 * b]]))
            assert d.cost_J * (1 - 1e-12) <= J


def five_storey_specimen() -> Specimen:
    b = ShearBuilding((20, 20, 20, 20, 15), (30000, 28000, 26000, 24000, 22000), Damping("modal", (0.005,)))
    atmd = Atmd.tuned(4, 1.0, 2.0, float(b.natural_frequencies_hz()[0]), 0.15)
    return Specimen("5-storey", BuildingWithAtmds(b, (atmd,)), 0.005, IirFilter.paper(),
                    DesignWeights(), None)


@pytest.mark.parametrize("start", [NEUTRAL_GAINS, PAPER_GAINS])
def test_margin_decides_on_the_five_storey_building(start):
    spec = five_storey_specimen()
    d = design_phase_gains(spec, start, robust=False)
    assert d.margin_active, d.margin_reason
    assert "margin decided" in d.margin_reason and "spectral radius" in d.margin_reason
    assert d.spectral_radius <= spec.design.max_spectral_radius
    assert d.spectral_radius > spec.design.max_spectral_radius - 0.1 * (1 - spec.design.max_spectral_radius)


def test_damping_ratio_margin_decides_and_is_kept():
    spec = five_storey_specimen()
    margin = Margin(max_spectral_radius=1.0, min_damping_ratio=0.003, dt=spec.dt)
    d = design_phase_gains(spec, PhaseGains(100.0, 0.5), margin=margin, robust=False)
    assert d.margin_active and "damping ratio" in d.margin_reason
    assert d.result.min_damping_ratio >= 0.003 - 1e-9


def test_discrete_damping_ratio_recovers_continuous_pole():
    dt, zeta, wn = 0.005, 0.05, 2 * np.pi * 1.4
    s = -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)
    assert discrete_damping_ratios(np.array([np.exp(s * dt)]), dt)[0] == pytest.approx(zeta, rel=1e-9)


def test_unstable_start_and_bad_weights_are_refused(specimen):
    model = specimen.complete_model()
    prob = design_problem(specimen, model)
    with pytest.raises(UnstableError, match="starting gains"):
        optimise_output_feedback(prob, model.phase_gain_matrix(PhaseGains(5000.0, 0.9)))
    with pytest.raises(UnstableError, match="spectral radius"):
        prob.evaluate(model.phase_gain_matrix(PhaseGains(5000.0, 0.9)))
    p = random_problem()
    with pytest.raises(ConfigError, match="R"):
        OutputFeedbackProblem(p.A, p.B, p.V, p.Q, -np.eye(2), p.Z0)
    with pytest.raises(ConfigError, match="V"):
        OutputFeedbackProblem(p.A, p.B, p.V[:, :3], p.Q, p.R, p.Z0)
