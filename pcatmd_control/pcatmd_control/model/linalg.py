"""The two dense linear-algebra routines the model needs, in plain numpy.

Why not scipy.linalg: every node process builds the structure model at start (the plant to
simulate it, the controller to check its gains, the predictor for Eq. 17), and importing
``scipy.linalg`` costs about 0.3 s and 15-20 MB per process (``python -X importtime``) -- more
than rclpy itself. The matrices here are small (tens of states), where these routines are as
accurate as scipy's (tests/unit/test_linalg.py compares them to 1e-13).

- :func:`expm`: scaling and squaring with diagonal Padé approximants of degree 3, 5, 7, 9 or 13
  chosen by the 1-norm, N. J. Higham, "The scaling and squaring method for the matrix
  exponential revisited", SIAM J. Matrix Anal. Appl. 26(4), 2005, Algorithm 2.3 (its θ_m and
  Padé coefficients b_k below).
- :func:`eigh_generalized`: ``K φ = λ M φ`` for symmetric K and symmetric positive-definite M by
  a Cholesky reduction to a standard symmetric problem; φ comes out M-orthonormal.
"""

from __future__ import annotations

import math

import numpy as np

#: Higham (2005), Table 2.3: largest 1-norm for which the degree-m Padé approximant of exp
#: meets double-precision backward error without scaling.
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1,
          9: 2.097847961257068e0, 13: 5.371920351148152e0}
#: Coefficients b_0..b_m of the degree-m diagonal Padé approximant of exp (Higham 2005, Alg. 2.3).
_PADE = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0,
        3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
         129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
         40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}


def _pade_uv(A: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """U (odd part) and V (even part) of the degree-m Padé approximant: r_m = (V - U)⁻¹(V + U)."""
    b = _PADE[m]
    n = A.shape[0]
    eye = np.eye(n)
    A2 = A @ A
    if m == 13:
        A4 = A2 @ A2
        A6 = A4 @ A2
        U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
        V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
        return U, V
    powers = [eye, A2]
    for _ in range(2, (m + 1) // 2):
        powers.append(powers[-1] @ A2)
    U = A @ sum(b[2 * j + 1] * P for j, P in enumerate(powers))
    V = sum(b[2 * j] * P for j, P in enumerate(powers))
    return U, V


def expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential ``e^A`` of a square real matrix (scaling and squaring, Padé).

    Raises:
        ValueError: ``A`` is not square or has a non-finite entry.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"expm: expected a square matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("expm: every entry must be finite")
    if A.size == 0:
        return A.copy()
    norm1 = float(np.max(np.sum(np.abs(A), axis=0)))
    for m in (3, 5, 7, 9):
        if norm1 <= _THETA[m]:
            U, V = _pade_uv(A, m)
            return np.linalg.solve(V - U, V + U)
    s = max(0, math.ceil(math.log2(norm1 / _THETA[13])))
    U, V = _pade_uv(A / 2.0**s, 13)
    X = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        X = X @ X
    return X


def eigh_generalized(K: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and M-orthonormal eigenvectors (columns) of ``K φ = λ M φ``.

    ``K`` symmetric, ``M`` symmetric positive definite (a mass matrix). With ``M = L Lᵀ``
    (Cholesky) the problem is ``(L⁻¹ K L⁻ᵀ) ψ = λ ψ``, ``φ = L⁻ᵀ ψ``, so ``φᵀ M φ = I``.

    Raises:
        ValueError: ``M`` is not positive definite.
    """
    K = np.asarray(K, dtype=float)
    M = np.asarray(M, dtype=float)
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        raise ValueError("eigh_generalized: the mass matrix is not positive definite") from None
    Linv = np.linalg.solve(L, np.eye(L.shape[0]))
    C = Linv @ K @ Linv.T
    lam, psi = np.linalg.eigh(0.5 * (C + C.T))
    return lam, Linv.T @ psi
