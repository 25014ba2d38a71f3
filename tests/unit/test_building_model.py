"""The shear building + ATMD model against Table 1/2 and physics (Eqs. 1-5)."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Atmd, BuildingWithAtmds, Damping, ShearBuilding
from pcatmd_control.model.state_space import StructureModel, zoh_discretize
from scipy.linalg import expm

FRAME = ShearBuilding((16.97, 12.95, 33.93), (24231.9, 7013.6, 7455.8), Damping("modal", (0.003,)))


def test_table1_natural_frequencies_and_participation_to_printed_digits() -> None:
    # Within one unit of Table 1's last printed digit (1.4293/5.0550/7.2740 Hz, 79.06/11.27/9.67 %).
    np.testing.assert_allclose(FRAME.natural_frequencies_hz(), [1.429, 5.054, 7.273], atol=1.1e-3)
    np.testing.assert_allclose(FRAME.modal_participation_pct(), [79.0, 11.3, 9.7], atol=0.1)
    assert FRAME.modal_participation_pct().sum() == pytest.approx(100.0)


def test_table2_kd_cd_follow_from_frequency_ratio_1_and_damping_ratio_02() -> None:
    f1 = FRAME.natural_frequencies_hz()[0]
    tuned = Atmd.tuned(3, 1.40, 3.73, frequency_hz=1.0 * f1, damping_ratio=0.2)
    assert tuned.stiffness == pytest.approx(413.865, rel=1e-3)
    assert tuned.damping == pytest.approx(18.436, rel=1e-3)


def test_mass_and_stiffness_matrices_are_symmetric_positive_definite() -> None:
    system = BuildingWithAtmds(FRAME, (Atmd(3, 1.40, 3.73, 413.865, 18.436),))
    M, C, K = system.matrices()
    for X in (M, C, K):
        np.testing.assert_allclose(X, X.T, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    assert np.all(np.linalg.eigvalsh(K) > 0)
    # Modal damping reproduces 0.3 % in every mode of the bare frame.
    w, phi = FRAME.modes()
    modal_c = phi.T @ FRAME.damping_matrix() @ phi
    np.testing.assert_allclose(np.diag(modal_c) / (2 * w), 0.003, rtol=1e-9)


def test_zero_order_hold_equals_the_paper_formula_and_works_without_a_spring() -> None:
    system = BuildingWithAtmds(FRAME, (Atmd(3, 1.40, 3.73, 413.865, 18.436),))
    sm = StructureModel.build(system, 0.005)
    A, B = sm.continuous.A, sm.continuous.B
    Ad = expm(A * 0.005)
    np.testing.assert_allclose(sm.discrete.Ad, Ad, atol=1e-13)
    np.testing.assert_allclose(sm.discrete.Bd, np.linalg.solve(A, (Ad - np.eye(len(A))) @ B), atol=1e-12)
    # kd = 0: A is singular, the block exponential still gives a ZOH model (no NaN).
    free = BuildingWithAtmds(FRAME, (Atmd(3, 1.40, 3.73, 0.0, 18.436),))
    sm0 = StructureModel.build(free, 0.005)
    assert np.linalg.matrix_rank(sm0.continuous.A) < sm0.n_states
    assert np.all(np.isfinite(sm0.discrete.Bd))
    # A slider with no spring drifts under a constant force: ZOH of a double integrator part.
    cont = sm0.continuous
    d2 = zoh_discretize(cont, 0.01)
    np.testing.assert_allclose(d2.Ad, sm0.discrete.Ad @ sm0.discrete.Ad, atol=1e-12)


def test_uncontrolled_free_vibration_loses_energy_every_step() -> None:
    system = BuildingWithAtmds(FRAME, (Atmd(3, 1.40, 3.73, 413.865, 18.436),))
    sm = StructureModel.build(system, 0.005)
    M, _, K = system.matrices()
    n = system.n_dof
    z = np.zeros(sm.n_states)
    z[system.floor_dof(3)] = 0.01
    energy = []
    for _ in range(400):
        x, v = z[:n], z[n:]
        energy.append(0.5 * x @ K @ x + 0.5 * v @ M @ v)
        z = sm.discrete.Ad @ z
    assert np.all(np.diff(energy) < 0)


def test_absolute_acceleration_output_matches_finite_difference_of_velocity() -> None:
    system = BuildingWithAtmds(FRAME, (Atmd(3, 1.40, 3.73, 413.865, 18.436),))
    sm = StructureModel.build(system, 0.005)
    rng = np.random.default_rng(1)
    z = rng.normal(size=sm.n_states) * 1e-3
    u, xg = 3.0, 0.7
    C_sa, D_sa = sm.absolute_acceleration(3)
    zdot = sm.continuous.A @ z + sm.continuous.B[:, 0] * u + sm.continuous.E[:, 0] * xg
    assert (C_sa @ z + D_sa[0] * u) == pytest.approx(zdot[sm.n_dof + system.floor_dof(3)] + xg, rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"floor_masses": (16.97, -1.0, 33.93)}, "building.floor_masses"),
        ({"storey_stiffnesses": (1.0, 2.0)}, "building.storey_stiffnesses"),
    ],
)
def test_bad_building_input_names_the_field(kwargs: dict, field: str) -> None:
    base = {"floor_masses": (16.97, 12.95, 33.93), "storey_stiffnesses": (24231.9, 7013.6, 7455.8)}
    base.update(kwargs)
    with pytest.raises(ConfigError, match=field):
        ShearBuilding(**base)


def test_atmd_floor_outside_the_building_is_refused() -> None:
    with pytest.raises(ConfigError, match="atmd.floor"):
        BuildingWithAtmds(FRAME, (Atmd(4, 1.40, 3.73, 413.865, 18.436),))
