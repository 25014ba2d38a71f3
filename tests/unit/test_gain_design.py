"""PCA-ATMD gain design on the complete model (Sec. 4.5): weights, Eq. 15 and refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pcatmd_control.design.gain_design import (
    check_filter_in_loop,
    check_gains,
    design_phase_gains,
    design_problem,
    phase_cost,
    structure_weight_matrix,
)
from pcatmd_control.errors import UnstableError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains


def test_Q_weights_floor_displacements_by_ks_and_velocities_by_ms_only(specimen):
    model = specimen.complete_model()
    Q = structure_weight_matrix(specimen, model)
    sm, b, w = model.structure, specimen.system.building, specimen.design.structure_weight
    rng = np.random.default_rng(0)
    z = rng.normal(size=model.n_states)
    # Floor displacements and velocities read through the model's own rows, top floor first.
    x = np.array([sm.displacement_row(f) @ z[: sm.n_states] for f in range(b.n_floors, 0, -1)])
    v = np.array([sm.velocity_row(f) @ z[: sm.n_states] for f in range(b.n_floors, 0, -1)])
    expected = w * (x @ b.stiffness_matrix() @ x + v @ b.mass_matrix() @ v)
    assert z @ Q @ z == pytest.approx(expected, rel=1e-12)
    # No cost on the slider's displacement/velocity nor on the filter's registers.
    floor_rows = sum(np.abs(sm.displacement_row(f)) + np.abs(sm.velocity_row(f))
                     for f in range(1, b.n_floors + 1))
    weighted = np.concatenate([floor_rows, np.zeros(model.n_states - sm.n_states)]) > 0
    free = np.flatnonzero(~weighted)
    assert free.size == 2 + (model.n_states - sm.n_states)  # slider x_d, ẋ_d and the filter
    assert np.all(Q[free, :] == 0) and np.all(Q[:, free] == 0)
    assert np.allclose(Q, Q.T)


def test_problem_uses_outer_product_Z0_and_output_matrix(specimen):
    model = specimen.complete_model()
    prob = design_problem(specimen, model)
    assert np.allclose(prob.Z0, model.E @ model.E.T)
    assert np.allclose(prob.V, model.output_matrix())
    assert np.allclose(prob.R, specimen.design.control_weight_R)


@pytest.mark.parametrize("robust", [True, False])
def test_design_beats_paper_gains_and_backs_out_gains_with_eq15(specimen, robust):
    d = design_phase_gains(specimen, robust=robust)
    model = specimen.complete_model()
    assert d.cost_J <= d.cost_J_paper_gains
    assert d.cost_J_paper_gains == pytest.approx(phase_cost(specimen, PAPER_GAINS), rel=1e-12)
    assert phase_cost(specimen, d.gains) == pytest.approx(d.cost_J, rel=1e-9)
    # Eq. 13 of the backed-out (Ga, ga) reproduces the optimiser's G.
    np.testing.assert_allclose(model.phase_gain_matrix(d.gains), d.G, rtol=1e-12)
    assert d.spectral_radius < 1 and d.iterations > 0


def test_scaling_Q_and_R_together_scales_J_but_not_the_gains(specimen):
    d1 = design_phase_gains(specimen, robust=False)
    w = specimen.design
    scaled = dataclasses.replace(specimen, design=dataclasses.replace(
        w, control_weight_R=3 * w.control_weight_R, structure_weight=3 * w.structure_weight))
    d3 = design_phase_gains(scaled, robust=False)
    assert d3.cost_J == pytest.approx(3 * d1.cost_J, rel=1e-8)
    assert d3.gains.ga == pytest.approx(d1.gains.ga, rel=1e-4)
    assert d3.gains.Ga == pytest.approx(d1.gains.Ga, rel=1e-3)


def test_check_gains_refuses_destabilising_gains(specimen):
    check_gains(specimen, PAPER_GAINS)
    with pytest.raises(UnstableError, match=r"unstable \(spectral radius"):
        check_gains(specimen, PhaseGains(Ga=6 * PAPER_GAINS.Ga, ga=PAPER_GAINS.ga))
    with pytest.raises(UnstableError):
        phase_cost(specimen, PhaseGains(Ga=6 * PAPER_GAINS.Ga, ga=PAPER_GAINS.ga))


def test_filter_stable_by_itself_but_destabilising_the_loop_is_refused_as_such(specimen):
    sos = specimen.filter.sos.copy()
    sos[-1, :3] *= -1.0  # same poles (stable), inverted sign: positive acceleration feedback
    flipped = dataclasses.replace(specimen, filter=IirFilter(sos))
    with pytest.raises(UnstableError, match="stable by itself.*closed loop"):
        check_filter_in_loop(flipped, PAPER_GAINS)
    check_filter_in_loop(specimen, PAPER_GAINS)
