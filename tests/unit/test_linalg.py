"""pcatmd_control.model.linalg (numpy only, so node processes never import scipy.linalg) agrees with
scipy.linalg: expm over every Padé branch and scaling, the ZOH block of the specimen, and the
generalised symmetric eigenproblem with M-orthonormal modes."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl
from pcatmd_control.model.linalg import eigh_generalized, expm


@pytest.mark.parametrize("n", [1, 2, 5, 12, 25])
@pytest.mark.parametrize("norm", [1e-6, 1e-2, 0.2, 0.9, 2.0, 5.0, 40.0])
def test_expm_equals_scipy_on_every_pade_branch(n, norm):
    rng = np.random.default_rng(n * 1000 + int(norm * 100))
    A = rng.normal(size=(n, n))
    A *= norm / np.max(np.sum(np.abs(A), axis=0))  # 1-norm = norm: picks the degree / scaling
    want = sl.expm(A)
    np.testing.assert_allclose(expm(A), want, rtol=1e-12, atol=1e-13 * np.max(np.abs(want)))


def test_expm_of_a_rotation_and_a_nilpotent_matrix_is_exact():
    t = 0.7
    np.testing.assert_allclose(expm(np.array([[0.0, -t], [t, 0.0]])),
                               [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]], rtol=1e-14, atol=1e-15)
    N = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(expm(N), np.eye(3) + N + N @ N / 2, rtol=0, atol=1e-15)


def test_zoh_block_of_the_specimen_equals_scipys(specimen):
    c = specimen.structure_model().continuous
    n, nu, ne = c.A.shape[0], c.B.shape[1], c.E.shape[1]
    big = np.zeros((n + nu + ne,) * 2)
    big[:n, :n], big[:n, n:n + nu], big[:n, n + nu:] = c.A, c.B, c.E
    want = sl.expm(big * specimen.dt)
    np.testing.assert_allclose(expm(big * specimen.dt), want, rtol=1e-12, atol=1e-14 * np.max(np.abs(want)))


def test_expm_refuses_non_square_and_non_finite_input():
    with pytest.raises(ValueError, match="square"):
        expm(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        expm(np.array([[np.nan]]))


def test_generalised_eigenproblem_equals_scipy_with_m_orthonormal_modes(specimen):
    b = specimen.system.building
    K, M = b.stiffness_matrix(), b.mass_matrix()
    lam, phi = eigh_generalized(K, M)
    want_lam, want_phi = sl.eigh(K, M)
    np.testing.assert_allclose(lam, want_lam, rtol=1e-13)
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(len(lam)), atol=1e-13)
    np.testing.assert_allclose(K @ phi, M @ phi * lam, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(np.abs(phi), np.abs(want_phi), rtol=1e-10, atol=1e-12)  # up to sign
    rng = np.random.default_rng(2)
    X = rng.normal(size=(6, 6))
    Mfull = X @ X.T + 6 * np.eye(6)  # a non-diagonal mass matrix
    Kfull = (X + X.T) @ (X + X.T).T
    lam, phi = eigh_generalized(Kfull, Mfull)
    np.testing.assert_allclose(lam, sl.eigh(Kfull, Mfull, eigvals_only=True), rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(phi.T @ Mfull @ phi, np.eye(6), atol=1e-12)
    with pytest.raises(ValueError, match="positive definite"):
        eigh_generalized(np.eye(2), -np.eye(2))
