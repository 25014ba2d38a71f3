"""Discrete-time static output feedback (paper Appendix, Eqs. A7-A12), for any plant.

Plant ``z[k+1] = A z + B u``, outputs ``y = V z``, control ``u = G y`` (G is m×p). The cost
``J = Σ_k (zᵀQz + uᵀRu)`` averaged over initial states with ``E[z0 z0ᵀ] = Z0`` is

* ``J(G) = tr(H·Z0)`` with ``Acl = A + B G V`` and ``Acl'ᵀ H Acl - H + Q + VᵀGᵀRGV = 0`` (Eq. A7/A9),
* ``dJ/dG = 2[(R + BᵀHB) G V L Vᵀ + BᵀHA L Vᵀ]`` (Eq. A11) with ``Acl L Aclᵀ - L + Z0 = 0``
  (Eq. A10).

The plain Levine-Athans fixed point (set Eq. A11 to zero and solve for G, Eq. A12) walks into
destabilising gains on the paper's model (REFERENCE §4). Here J is minimised instead by BFGS on
the free entries of G with a backtracking line search that accepts only iterates inside the
user's stability margin (largest spectral radius, smallest damping ratio of the discrete
eigenvalues mapped to ``s = ln(λ)/Δt``). When the search is held up by the margin, not by a
vanishing gradient, a constrained polish (SLSQP on the margin) finishes on the boundary and the
result says the margin decided (``margin_active``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import matrix_balance, rsf2csf, schur, solve_triangular
from scipy.optimize import minimize

from pcatmd_control.design.progress import report
from pcatmd_control.errors import ConfigError, UnstableError


@dataclass(frozen=True)
class Margin:
    """Stability margin the gains must keep.

    Attributes:
        max_spectral_radius: largest allowed ``max|λ(A + BGV)|`` (< 1 keeps a margin; 1 = none).
        min_damping_ratio: smallest allowed damping ratio of any closed-loop eigenvalue, from
            ``s = ln(λ)/dt`` (needs ``dt``); 0 = none.
        dt: sample time (s), only used for the damping ratio.
    """

    max_spectral_radius: float = 1.0
    min_damping_ratio: float = 0.0
    dt: float | None = None

    def __post_init__(self) -> None:
        if not 0 < self.max_spectral_radius <= 1:
            raise ConfigError(f"max_spectral_radius: must be in (0, 1], got {self.max_spectral_radius}")
        if not 0 <= self.min_damping_ratio < 1:
            raise ConfigError(f"min_damping_ratio: must be in [0, 1), got {self.min_damping_ratio}")
        if self.min_damping_ratio > 0 and not (self.dt and self.dt > 0):
            raise ConfigError("min_damping_ratio: needs the sample time dt > 0 s")


class SchurLoop:
    """One complex Schur factorisation of a closed loop ``Acl``, shared by every Lyapunov (Stein)
    equation on it: H of Eq. A9, L of Eq. A10, the adjoints of the RMS limits, the H2 norm.

    The states are first rescaled by a diagonal balancing ``Acl = D Ab D⁻¹`` (filter registers
    in companion form differ from the structure's by many decades); then ``Ab = U T Uᴴ`` (complex
    Schur, T upper triangular, U unitary; backward stable, O(n³)). In those coordinates
    ``T Y Tᴴ - Y + C̃ = 0`` is solved one column at a time by triangular solves with the
    diagonal ``1 - conj(λj)·λi`` (Kitagawa 1977; Barraud 1977), O(n³) in all -- the same
    coefficients as the exact solution, so unlike scipy's "bilinear" method it keeps its accuracy
    when a pole nears λ = -1 (which happens on the paper's model at large Ga), and unlike an
    eigen-decomposition it needs no well-conditioned eigenvectors (a tall building's loop is
    close to defective). Where the eigenvectors are well conditioned (cond < 1e8) the
    eigenvector-basis formula is used first, residual-checked (more accurate there; the same
    O(n³)). The Kronecker ("direct") solve, O(n⁶) time and O(n⁴) memory, is used nowhere.

    Attributes:
        eigenvalues: the eigenvalues of ``Acl`` (the diagonal of T).
    """

    def __init__(self, Acl: np.ndarray) -> None:
        Acl = np.asarray(Acl, dtype=float)
        Ab, (d, _perm) = matrix_balance(Acl, permute=False, separate=True)
        self.d = d
        self.Ab = Ab
        self.n = Acl.shape[0]
        self._last: tuple[bytes, np.ndarray] | None = None
        self._schur: tuple[np.ndarray, np.ndarray] | None = None
        # Well-conditioned eigenvectors (the paper's and the 10-storey loops): the diagonal formula
        # ``(WᵀQW)_ij / (1 - λiλj)`` in the eigenvector basis, residual-checked, is exact to a few
        # ulps where the Schur recursion accumulates rounding over its columns (J's finite
        # differences at the robust design need J to about 1e-13). Otherwise, or when a residual
        # is poor, the Schur recursion.
        lam, W = np.linalg.eig(Ab)
        self._eig: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if np.all(np.isfinite(lam)) and np.linalg.cond(W) < 1e8:
            self._eig = (W, np.linalg.inv(W), 1.0 - np.outer(lam, lam))
        self.eigenvalues = lam if self._eig is not None else np.diag(self._schur_form()[0]).copy()

    def _schur_form(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, U) of ``Ab = U T Uᴴ``, made on first use. Real Schur then its complex form: the
        same T as a complex Schur, at about half its cost."""
        if self._schur is None:
            self._schur = rsf2csf(*schur(self.Ab, output="real"))
        return self._schur

    @property
    def T(self) -> np.ndarray:
        return self._schur_form()[0]

    @property
    def U(self) -> np.ndarray:
        return self._schur_form()[1]

    def _eig_solve(self, Cb: np.ndarray, adjoint: bool) -> np.ndarray | None:
        """The eigenvector-basis solution of the balanced stack Cb, or None (no good basis, or a
        residual above 1e-9 of its right-hand side)."""
        if self._eig is None:
            return None
        W, Winv, den = self._eig
        Ab = self.Ab
        if adjoint:
            Xb = np.real(Winv.T @ ((W.T @ Cb @ W) / den) @ Winv)
            res = Ab.T @ Xb @ Ab - Xb + Cb
        else:
            Xb = np.real(W @ ((Winv @ Cb @ Winv.T) / den) @ W.T)
            res = Ab @ Xb @ Ab.T - Xb + Cb
        ok = np.linalg.norm(res, axis=(1, 2)) <= 1e-9 * np.maximum(np.linalg.norm(Cb, axis=(1, 2)), 1e-300)
        if not np.all(ok):
            return None
        return 0.5 * (Xb + np.swapaxes(Xb, -1, -2))

    def eigen_basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(λ, X, Y)`` with ``Acl = X·diag(λ)·Y`` and ``Y·X = I`` (X: right eigenvectors as
        columns, Y: left eigenvectors as rows, in the loop's own coordinates), or None when the
        eigenvectors are too ill-conditioned to use (the Schur recursion serves the solves)."""
        if self._eig is None:
            return None
        W, Winv, _den = self._eig
        return self.eigenvalues, self.d[:, None] * W, Winv / self.d[None, :]

    def eigenvalue_derivatives(self, B: np.ndarray, V: np.ndarray,
                               dGs: list[np.ndarray]) -> np.ndarray | None:
        """``dλ_i`` of every eigenvalue along ``Acl + B·dG_k·V`` for each direction k (n×k):
        first-order perturbation ``dλ_i = y_i·B·dG·V·x_i`` (left/right eigenvectors of
        :meth:`eigen_basis`, ``y_i·x_i = 1``); None without a usable eigenvector basis.
        O(n·m·p) per direction on the one factorisation the Lyapunov solves use."""
        basis = self.eigen_basis()
        if basis is None:
            return None
        _lam, X, Y = basis
        YB = Y @ B  # n×m
        VX = V @ X  # p×n
        return np.stack([np.einsum("ij,ji->i", YB @ dG, VX) for dG in dGs], axis=1)

    def adjoint_projections(self, ws: np.ndarray, left: np.ndarray, right: np.ndarray
                            ) -> np.ndarray | None:
        """``leftᵀ·P_i·right`` for every row ``w_i`` of ``ws`` (k×n), where
        ``Aclᵀ P_i Acl - P_i + w_iᵀw_i = 0``, without forming any P_i; None without a usable
        eigenvector basis.

        In the eigenvector basis ``P_i = Yᵀ·(a aᵀ ⊘ (1 - λλᵀ))·Y`` with ``a = Xᵀ w_i`` (rank-one
        right-hand side), so ``leftᵀ P_i right = (Y left)ᵀ·(a aᵀ ⊘ (1 - λλᵀ))·(Y right)``: O(n²)
        per row instead of the O(n³) of a solve (the gradients of the RMS limits, one per row).
        Accuracy is that of the eigenvector basis (cond(X) < 1e8); the limits' values themselves
        come from the residual-checked L of :meth:`solve`."""
        if self._eig is None:
            return None
        _W, _Winv, den = self._eig
        _lam, X, Y = self.eigen_basis()  # type: ignore[misc]
        Yl, Yr = Y @ left, Y @ right  # n×m, n×p
        A = np.atleast_2d(ws) @ X  # k×n: row i is (Xᵀ w_i)ᵀ
        inner = np.matmul(1.0 / den, A[:, :, None] * Yr[None])  # Σ_j a_j (Y right)_jq / den_ij
        return np.real(np.einsum("ki,ir,kiq->krq", A, Yl, inner))

    def _to_schur(self, C: np.ndarray) -> np.ndarray:
        return self.U.conj().T @ C @ self.U

    def _from_schur(self, Y: np.ndarray) -> np.ndarray:
        X = np.real(self.U @ Y @ self.U.conj().T)
        return 0.5 * (X + np.swapaxes(X, -1, -2))

    def _stein(self, Ct: np.ndarray, adjoint: bool) -> np.ndarray:
        """``T Y Tᴴ - Y + Ct = 0`` (``adjoint``: ``Tᴴ Y T - Y + Ct = 0``) for a stack ``Ct``
        (k×n×n), one column of Y at a time: column j of ``T Y Tᴴ`` is ``T·Σ_{l>=j} conj(T_jl)·y_l``
        (of ``Tᴴ Y T``: ``Tᴴ·Σ_{l<=j} T_lj·y_l``), so each column is one triangular solve with
        the columns already known on the right-hand side, for all k at once."""
        T, n = self.T, self.n
        k = Ct.shape[0]
        Th = np.ascontiguousarray(T.conj().T)
        # cols[l] = column l of every Y of the stack (n×k), contiguous so that the weighted sum
        # over the known columns is one matrix-vector product.
        cols = np.zeros((n, n, k), dtype=complex)
        rhs_all = -np.transpose(Ct, (2, 1, 0))  # rhs_all[j] = -(column j of every Ct), n×k
        M = np.empty((n, n), dtype=complex)
        order = range(n) if adjoint else range(n - 1, -1, -1)
        for j in order:
            rhs = rhs_all[j]
            if adjoint:
                if j:
                    acc = (T[:j, j] @ cols[:j].reshape(j, n * k)).reshape(n, k)
                    rhs = rhs - Th @ acc
                np.multiply(Th, T[j, j], out=M)
            else:
                if j < n - 1:
                    acc = (T[j, j + 1:].conj() @ cols[j + 1:].reshape(n - 1 - j, n * k)).reshape(n, k)
                    rhs = rhs - T @ acc
                np.multiply(T, np.conj(T[j, j]), out=M)
            M.flat[:: n + 1] -= 1.0
            cols[j] = solve_triangular(M, rhs, lower=adjoint, check_finite=False)
        return np.transpose(cols, (2, 1, 0))  # Y[s][i, l] = cols[l][i, s]

    def solve(self, C: np.ndarray) -> np.ndarray:
        """X with ``Acl X Aclᵀ - X + C = 0`` (the form of Eq. A10); C symmetric n×n or a stack
        k×n×n. The last n×n solution is kept: J's L and the RMS limits' L are one solve."""
        C = np.asarray(C, dtype=float)
        if C.ndim == 2:
            key = np.ascontiguousarray(C).tobytes()
            if self._last is not None and self._last[0] == key:
                return self._last[1].copy()
        stack = C if C.ndim == 3 else C[None]
        Cb = stack / self.d[:, None] / self.d[None, :]
        Xb = self._eig_solve(Cb, adjoint=False)
        if Xb is None:
            Xb = self._from_schur(self._stein(self._to_schur(Cb), adjoint=False))
        X = self.d[:, None] * Xb * self.d[None, :]
        if C.ndim == 3:
            return X
        self._last = (key, X[0])
        return X[0].copy()

    def solve_adjoint(self, C: np.ndarray) -> np.ndarray:
        """X with ``Aclᵀ X Acl - X + C = 0`` (the form of Eq. A9); C symmetric n×n or a stack
        k×n×n."""
        C = np.asarray(C, dtype=float)
        stack = C if C.ndim == 3 else C[None]
        Cb = self.d[:, None] * stack * self.d[None, :]
        Xb = self._eig_solve(Cb, adjoint=True)
        if Xb is None:
            Xb = self._from_schur(self._stein(self._to_schur(Cb), adjoint=True))
        X = Xb / self.d[:, None] / self.d[None, :]
        return X if C.ndim == 3 else X[0]

    def adjoint_min_eig_rel(self, X: np.ndarray) -> float:
        """Smallest eigenvalue of the balanced ``D X D`` relative to its largest (the same
        inertia as X; negative means X is not positive semi-definite)."""
        Xb = self.d[:, None] * X * self.d[None, :]
        e = np.linalg.eigvalsh(0.5 * (Xb + Xb.T))
        return float(e[0] / max(abs(e[-1]), 1e-300))


def solve_stein(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """X with ``A X Aᵀ - X + C = 0`` for a Schur-stable A, O(n³) (:class:`SchurLoop`)."""
    return SchurLoop(A).solve(C)


def _lyapunov_pair(Acl: np.ndarray, Qbar: np.ndarray, Z0: np.ndarray,
                   loop: SchurLoop | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve ``Aclᵀ H Acl - H + Qbar = 0`` (Eq. A9) and ``Acl L Aclᵀ - L + Z0 = 0`` (Eq. A10) on
    one Schur factorisation (:class:`SchurLoop`, ``loop`` when already made for Acl).

    Returns:
        H, L and the smallest eigenvalue of the balanced ``Hb = D H D`` relative to its largest
        (same inertia as H; negative means H is not positive semi-definite).
    """
    loop = loop or SchurLoop(Acl)
    H = loop.solve_adjoint(Qbar)
    L = loop.solve(Z0)
    return H, L, loop.adjoint_min_eig_rel(H)


def _lyapunov_adjoints(Acl: np.ndarray, W: np.ndarray, Z0: np.ndarray,
                       loop: SchurLoop | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """L of Eq. A10 and, for every row w of W, P with ``Aclᵀ P Acl - P + wᵀw = 0``: one Schur
    factorisation for all of them (:class:`SchurLoop`)."""
    loop = loop or SchurLoop(Acl)
    L = loop.solve(Z0)
    W = np.atleast_2d(W)
    if W.shape[0] == 0:
        return L, []
    Ps = loop.solve_adjoint(W[:, :, None] * W[:, None, :])
    return L, list(Ps)


def discrete_damping_ratios(eigs: np.ndarray, dt: float) -> np.ndarray:
    """Damping ratio ``-Re(s)/|s|`` of each discrete eigenvalue via ``s = ln(λ)/dt``.

    Eigenvalues at the origin (infinitely fast, e.g. pure delays) count as fully damped (1).
    """
    eigs = np.asarray(eigs, dtype=complex)
    out = np.ones(eigs.shape)
    nz = np.abs(eigs) > 1e-12
    s = np.log(eigs[nz]) / dt
    mag = np.abs(s)
    out[nz] = np.where(mag > 0, -s.real / np.where(mag > 0, mag, 1.0), 0.0)
    return out


@dataclass
class Evaluation:
    """J, its gradient and the Lyapunov solutions at one G."""

    G: np.ndarray
    J: float
    grad: np.ndarray
    H: np.ndarray
    L: np.ndarray
    spectral_radius: float
    min_damping_ratio: float
    lyapunov_residual: float


@dataclass
class OutputFeedbackResult:
    """Outcome of :func:`optimise_output_feedback`.

    Attributes:
        G: the gain matrix (m×p), ``u = G·V·z``.
        J: ``tr(H·Z0)`` at G.
        grad_norm: ``‖dJ/dG‖`` over the free entries (Frobenius).
        rel_grad: ``‖dJ/dG ⊙ G‖ / J`` -- scale-free first-order optimality measure.
        iterations: BFGS iterations (+ polish iterations).
        spectral_radius: ``max|λ(A + BGV)|``.
        min_damping_ratio: smallest closed-loop damping ratio (nan without dt).
        margin_active: True when the stability margin, not a vanishing gradient, decided G.
        margin_reason: one line saying which, with numbers.
        elapsed_s: wall time of the optimisation (s).
        history: every accepted iterate's G (each Schur-stable inside the margin).
        J_start: J at the starting gains.
    """

    G: np.ndarray
    J: float
    grad_norm: float
    rel_grad: float
    iterations: int
    spectral_radius: float
    min_damping_ratio: float
    margin_active: bool
    margin_reason: str
    elapsed_s: float
    J_start: float
    history: list[np.ndarray] = field(default_factory=list)


@dataclass(frozen=True)
class OutputLimit:
    """An RMS limit on an output ``y = c·z + d·u`` of the loop driven by Z0 (``u = G V z``, so
    ``y = (c + d·G·V)·z = w·z``): ``scale·sqrt(w·L·wᵀ) <= limit``.

    L is the state covariance of Eq. A10 (``Acl L Aclᵀ - L + Z0 = 0``); ``scale`` turns the response
    to the unit input of Z0 into the RMS under the design excitation
    (:meth:`pcatmd_control.design.response_limits.ResponseLimits.excitation_scale`).

    Attributes:
        name: what is limited, for the report ("stroke floor10", "force floor10").
        row: c, length n (a stroke: the slider's displacement relative to its floor).
        scale: multiplier of ``sqrt(w·L·wᵀ)`` (units of the output per unit of the input).
        limit: largest RMS allowed (units of the output, > 0).
        feedthrough: d, length m (a force: the unit vector of that ATMD's u); None = zeros.
    """

    name: str
    row: np.ndarray
    scale: float
    limit: float
    feedthrough: np.ndarray | None = None

    def weights(self, G: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``w = c + d·G·V`` (length n)."""
        return self.row if self.feedthrough is None else self.row + self.feedthrough @ G @ V


class OutputFeedbackProblem:
    """``min_G tr(H Z0)`` for ``z[k+1] = (A + B G V) z`` (Eqs. A7-A11).

    Args:
        A: n×n, B: n×m, V: p×n, Q: n×n (symmetric PSD), R: m×m (symmetric PD), Z0: n×n PSD.
        free: boolean m×p mask of the entries of G that are optimised (default: all).
        margin: the stability margin every accepted iterate keeps.
        output_limits: RMS limits on outputs (:class:`OutputLimit`), inequality constraints of
            the constrained solves (:func:`optimise_constrained`); none by default.
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        V: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        Z0: np.ndarray,
        free: np.ndarray | None = None,
        margin: Margin | None = None,
        output_limits: tuple[OutputLimit, ...] = (),
    ) -> None:
        self.A = np.asarray(A, dtype=float)
        self.B = np.atleast_2d(np.asarray(B, dtype=float))
        self.V = np.atleast_2d(np.asarray(V, dtype=float))
        self.Q = np.asarray(Q, dtype=float)
        self.R = np.atleast_2d(np.asarray(R, dtype=float))
        self.Z0 = np.asarray(Z0, dtype=float)
        n, m, p = self.A.shape[0], self.B.shape[1], self.V.shape[0]
        shapes = {"A": (self.A, (n, n)), "B": (self.B, (n, m)), "V": (self.V, (p, n)),
                  "Q": (self.Q, (n, n)), "R": (self.R, (m, m)), "Z0": (self.Z0, (n, n))}
        for name, (arr, shape) in shapes.items():
            if arr.shape != shape:
                raise ConfigError(f"output feedback {name}: expected shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f"output feedback {name}: every entry must be finite")
        if np.min(np.linalg.eigvalsh(0.5 * (self.R + self.R.T))) <= 0:
            raise ConfigError("control_weight_R: R must be positive definite (R > 0)")
        self.free = np.ones((m, p), dtype=bool) if free is None else np.asarray(free, dtype=bool)
        if self.free.shape != (m, p):
            raise ConfigError(f"output feedback free mask: expected shape {(m, p)}, got {self.free.shape}")
        self.margin = margin or Margin()
        self.output_limits = tuple(output_limits)
        for lim in self.output_limits:
            if np.asarray(lim.row).shape != (n,) or not (lim.limit > 0 and lim.scale > 0):
                raise ConfigError(f"output limit {lim.name}: expected a row of length {n}, scale > 0 "
                                  "and limit > 0")
        self.n_evaluations = 0
        self._loops: dict[bytes, SchurLoop] = {}
        self._eigs: dict[bytes, np.ndarray] = {}

    #: Closed loops whose Schur factorisation is kept: the line search, SLSQP's objective, its
    #: constraints and their Jacobian each ask at the same G, and a step rejected by the margin
    #: never needs its factorisation again.
    LOOP_CACHE_SIZE = 4

    def schur_loop(self, G: np.ndarray) -> SchurLoop:
        """The :class:`SchurLoop` of ``A + BGV``: one factorisation per G, shared by J and its
        gradient (Eqs. A9-A11), the RMS limits and (once made) the margin's eigenvalues."""
        G = np.ascontiguousarray(np.asarray(G, dtype=float).reshape(self.gain_shape))
        key = G.tobytes()
        loop = self._loops.pop(key, None)
        if loop is None:
            loop = SchurLoop(self.closed_loop(G))
            while len(self._loops) >= self.LOOP_CACHE_SIZE:
                self._loops.pop(next(iter(self._loops)))
        self._loops[key] = loop
        return loop

    def forget_loops(self) -> None:
        """Drop the kept factorisations and eigenvalues (a benchmark timing a fresh G)."""
        self._loops.clear()
        self._eigs.clear()

    def eigenvalues(self, G: np.ndarray) -> np.ndarray:
        """The eigenvalues of ``A + BGV``: from its :meth:`schur_loop` when that is already made,
        else by ``eigvals`` alone (about a third of a Schur factorisation: a finite-difference
        probe of the margin never needs the Lyapunov solutions), kept for the same G."""
        G = np.ascontiguousarray(np.asarray(G, dtype=float).reshape(self.gain_shape))
        key = G.tobytes()
        loop = self._loops.get(key)
        if loop is not None:
            return loop.eigenvalues
        eigs = self._eigs.pop(key, None)
        if eigs is None:
            eigs = np.linalg.eigvals(self.closed_loop(G))
            while len(self._eigs) >= self.LOOP_CACHE_SIZE:
                self._eigs.pop(next(iter(self._eigs)))
        self._eigs[key] = eigs
        return eigs

    @property
    def gain_shape(self) -> tuple[int, int]:
        return (self.B.shape[1], self.V.shape[0])

    def closed_loop(self, G: np.ndarray) -> np.ndarray:
        return self.A + self.B @ G @ self.V

    def margin_values(self, G: np.ndarray) -> tuple[float, float]:
        """(spectral radius, smallest damping ratio or nan) of ``A + BGV``."""
        eigs = self.eigenvalues(G)
        rho = float(np.max(np.abs(eigs)))
        if self.margin.dt:
            zeta = float(np.min(discrete_damping_ratios(eigs, self.margin.dt))) if rho < 1 else -1.0
        else:
            zeta = float("nan")
        return rho, zeta

    def margin_derivatives(self, G: np.ndarray, dGs: list[np.ndarray]
                           ) -> tuple[np.ndarray, np.ndarray] | None:
        """Derivatives of :meth:`margin_values` (spectral radius, smallest damping ratio) of
        ``A + BGV`` along each direction ``dG_k`` (two arrays of length k; the damping ratio's
        zeros without ``dt``): first-order eigenvalue perturbation on the loop's
        :meth:`schur_loop` (the factorisation J, its gradient and the RMS limits use), for the
        eigenvalue of largest modulus ``d|λ| = Re(conj(λ)·dλ)/|λ|`` and the least damped one
        (``s = ln λ/Δt = σ + iω``, ``ζ = -σ/|s|``, ``dζ = ω(σ·dω - ω·dσ)/|s|³``, ``ds = dλ/(λΔt)``).
        None when the eigenvectors are unusable (callers then difference the eigenvalues)."""
        G = np.asarray(G, dtype=float).reshape(self.gain_shape)
        loop = self.schur_loop(G)
        dlam = loop.eigenvalue_derivatives(self.B, self.V, dGs)
        if dlam is None:
            return None
        lam = loop.eigenvalues
        i = int(np.argmax(np.abs(lam)))
        d_rho = np.real(np.conj(lam[i]) * dlam[i]) / max(abs(lam[i]), 1e-300)
        d_zeta = np.zeros(len(dGs))
        dt = self.margin.dt
        if dt and np.max(np.abs(lam)) < 1.0:
            zetas = discrete_damping_ratios(lam, dt)
            j = int(np.argmin(zetas))
            if abs(lam[j]) > 1e-12:
                sv = np.log(lam[j]) / dt
                ds = dlam[j] / (lam[j] * dt)
                sig, om, r = sv.real, sv.imag, abs(sv)
                if r > 0:
                    d_zeta = om * (sig * ds.imag - om * ds.real) / r**3
        return np.asarray(d_rho, float), np.asarray(d_zeta, float)

    def within_margin(self, G: np.ndarray) -> bool:
        rho, zeta = self.margin_values(G)
        if not rho < 1.0 or rho > self.margin.max_spectral_radius:
            return False
        return not (self.margin.min_damping_ratio > 0 and zeta < self.margin.min_damping_ratio)

    def evaluate(self, G: np.ndarray) -> Evaluation:
        """J, dJ/dG, H and L at G.

        Raises:
            UnstableError: ``A + BGV`` is not Schur-stable, or H is not positive semi-definite
                (the Lyapunov solve lost accuracy near the stability boundary).
        """
        self.n_evaluations += 1
        G = np.asarray(G, dtype=float).reshape(self.gain_shape)
        Acl = self.closed_loop(G)
        if np.ascontiguousarray(G).tobytes() not in self._eigs:
            # Not probed by a line search first: the factorisation J needs gives the eigenvalues
            # too (not an eigenvalue computation of its own beside it).
            self.schur_loop(G)
        rho, zeta = self.margin_values(G)
        if not rho < 1.0:
            raise UnstableError(f"gains: closed loop A+BGV has spectral radius {rho:.6f} >= 1")
        K = G @ self.V
        Qbar = self.Q + K.T @ self.R @ K
        H, L, h_rel = _lyapunov_pair(Acl, Qbar, self.Z0, self.schur_loop(G))
        res = float(np.linalg.norm(Acl.T @ H @ Acl - H + Qbar) / max(float(np.linalg.norm(Qbar)), 1e-300))
        if h_rel < -1e-8 or res > 1e-6:
            raise UnstableError(
                f"gains: Lyapunov solution H not positive semi-definite (relative min eig {h_rel:.3g}, "
                f"residual {res:.1e}): too close to the stability boundary"
            )
        J = float(np.trace(H @ self.Z0))
        report(None, self.n_evaluations, J, "evaluation")
        BH = self.B.T @ H
        VLVt = self.V @ L @ self.V.T
        grad = 2.0 * ((self.R + BH @ self.B) @ G @ VLVt + BH @ self.A @ L @ self.V.T)
        return Evaluation(G, J, grad, H, L, rho, zeta, res)

    def cost(self, G: np.ndarray) -> float:
        return self.evaluate(G).J

    def output_rms(self, G: np.ndarray) -> np.ndarray:
        """``scale·sqrt(c·L·cᵀ)`` of every output limit at G (inf where the loop is unstable)."""
        if not self.output_limits:
            return np.zeros(0)
        G = np.asarray(G, dtype=float).reshape(self.gain_shape)
        loop = self.schur_loop(G)
        if not np.max(np.abs(loop.eigenvalues)) < 1.0:
            return np.full(len(self.output_limits), np.inf)
        L = loop.solve(self.Z0)
        out = []
        for o in self.output_limits:
            w = o.weights(G, self.V)
            out.append(o.scale * np.sqrt(max(float(w @ L @ w), 0.0)))
        return np.array(out)

    def output_rms_grad(self, G: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """The RMS of every output limit and its gradient dRMS/dG (m×p each).

        ``s = w·L·wᵀ = tr(P·Z0)`` with ``Aclᵀ P Acl - P + wᵀw = 0`` (``w = c + d·G·V``), so Eq. A11
        with Q = cᵀc, the cross term and R = dᵀd gives ``ds/dG = 2·(dᵀ w L Vᵀ + Bᵀ P Acl L Vᵀ)``;
        ``d RMS = scale·ds/(2·sqrt(s))``.
        """
        G = np.asarray(G, dtype=float).reshape(self.gain_shape)
        Acl = self.closed_loop(G)
        rms, grads = [], []
        ws = [o.weights(G, self.V) for o in self.output_limits]
        loop = self.schur_loop(G)
        L = loop.solve(self.Z0)
        ALV = Acl @ L @ self.V.T
        # Bᵀ·P_i·(Acl L Vᵀ) for every limit at once from the eigenvector basis (O(n²) each);
        # each P_i by a solve on the Schur form where the eigenvectors are unusable.
        proj: np.ndarray | list[np.ndarray] | None = (
            loop.adjoint_projections(np.array(ws), self.B, ALV) if ws else None)
        if proj is None:
            _L, Ps = _lyapunov_adjoints(Acl, np.array(ws), self.Z0, loop)
            proj = [self.B.T @ P @ ALV for P in Ps]
        for o, w, BPALV in zip(self.output_limits, ws, proj, strict=True):
            s_val = max(float(w @ L @ w), 1e-300)
            ds = 2.0 * BPALV
            if o.feedthrough is not None:
                ds = ds + 2.0 * np.outer(o.feedthrough, w @ L @ self.V.T)
            r = o.scale * np.sqrt(s_val)
            rms.append(r)
            grads.append(o.scale * ds / (2.0 * np.sqrt(s_val)))
        return np.asarray(rms), grads

    def output_slacks(self, G: np.ndarray, rms: np.ndarray | None = None) -> np.ndarray:
        """``(limit - RMS)/limit`` per output limit (>= 0 inside; -1 where the loop is unstable);
        ``rms``: :meth:`output_rms` at G when already known."""
        rms = self.output_rms(G) if rms is None else rms
        lim = np.array([o.limit for o in self.output_limits])
        with np.errstate(invalid="ignore"):
            return np.where(np.isfinite(rms), (lim - rms) / lim, -1.0) if rms.size else rms


def optimise_output_feedback(
    problem: OutputFeedbackProblem,
    G0: np.ndarray,
    *,
    rel_grad_tol: float = 1e-9,
    max_iter: int = 300,
    polish: bool = True,
    callback: Callable[[np.ndarray, float], None] | None = None,
    lower: np.ndarray | None = None,
) -> OutputFeedbackResult:
    """Minimise J from ``G0`` keeping every iterate inside ``problem.margin`` (and, with
    ``lower`` (shape of G, -inf = none), every free entry strictly above its lower bound).

    BFGS on the free entries of G, scaled by ``|G0|`` so a unit step means the same for every
    entry. The line search backtracks from the quasi-Newton step until the trial point is inside
    the margin, gives a positive semi-definite H, and decreases J (Armijo). Stopping:
    ``‖dJ/dG ⊙ G‖/J < rel_grad_tol`` (J is very flat near the optimum, so the test is on the
    gradient relative to J, in the gains' own units), or J stops decreasing.

    Raises:
        UnstableError: ``G0`` itself is outside the margin (no stable start).
    """
    t0 = time.perf_counter()
    G0 = np.asarray(G0, dtype=float).reshape(problem.gain_shape)
    if not problem.within_margin(G0):
        rho, zeta = problem.margin_values(G0)
        raise UnstableError(
            f"gains: starting gains are outside the stability margin (spectral radius {rho:.6f}, "
            f"limit {problem.margin.max_spectral_radius}; min damping ratio {zeta:.4g}, "
            f"limit {problem.margin.min_damping_ratio})"
        )
    mask = problem.free
    scale = np.where(np.abs(G0[mask]) > 0, np.abs(G0[mask]), 1.0)
    low = (np.full(int(mask.sum()), -np.inf) if lower is None
           else np.asarray(lower, dtype=float).reshape(G0.shape)[mask])
    if np.any(G0[mask] <= low):
        raise UnstableError("gains: starting gains are not above their lower bounds")

    def to_G(x: np.ndarray) -> np.ndarray:
        G = G0.copy()
        G[mask] = x * scale
        return G

    def inside(x: np.ndarray) -> bool:
        return bool(np.all(x * scale > low)) and problem.within_margin(to_G(x))

    def fg(x: np.ndarray) -> tuple[float, np.ndarray, Evaluation]:
        ev = problem.evaluate(to_G(x))
        return ev.J, ev.grad[mask] * scale, ev

    def rel_grad_of(ev: Evaluation) -> float:
        Gm = ev.G[mask]
        return float(np.linalg.norm(ev.grad[mask] * np.where(Gm != 0, Gm, 1.0)) / abs(ev.J))

    x = G0[mask] / scale
    J, g, ev = fg(x)
    J_start = J
    history = [to_G(x)]
    if callback:
        callback(history[-1], J)
    n = x.size
    Hinv = np.eye(n)
    fresh = True  # Hinv not yet scaled from curvature
    iterations = 0
    margin_hit = False
    margin_hits = 0  # consecutive line searches cut short by the margin
    stalls = 0
    while iterations < max_iter and rel_grad_of(ev) >= rel_grad_tol:
        iterations += 1
        d = -Hinv @ g
        if d @ g >= 0:  # lost descent: restart from steepest descent
            Hinv, fresh = np.eye(n), True
            d = -g
        if fresh:
            # Steepest-descent step sized for a 1 % drop of J, at most 10 % of the gains.
            gn = max(float(np.linalg.norm(g)), 1e-300)
            d = -g * min(0.01 * abs(J) / gn**2, 0.1 / gn)
        t, accepted, margin_hit = 1.0, False, False
        for _ in range(50):
            x_new = x + t * d
            if inside(x_new):
                try:
                    J_new, g_new, ev_new = fg(x_new)
                except UnstableError:
                    margin_hit = True
                else:
                    if J_new <= J + 1e-4 * t * (g @ d):
                        accepted = True
                        break
            else:
                margin_hit = True
            t *= 0.5
        if not accepted:
            break
        margin_hits = margin_hits + 1 if margin_hit else 0
        s, yv = x_new - x, g_new - g
        sy = float(s @ yv)
        if sy > 1e-12 * np.linalg.norm(s) * np.linalg.norm(yv):
            if fresh:
                Hinv = np.eye(n) * (sy / float(yv @ yv))
                fresh = False
            r = 1.0 / sy
            I = np.eye(n)
            Hinv = (I - r * np.outer(s, yv)) @ Hinv @ (I - r * np.outer(yv, s)) + r * np.outer(s, s)
        stalls = stalls + 1 if (J - J_new) <= 1e-15 * abs(J) else 0
        x, J, g, ev = x_new, J_new, g_new, ev_new
        history.append(to_G(x))
        report("unconstrained optimum (BFGS)", iterations, J)
        if callback:
            callback(history[-1], J)
        if stalls >= 3 or margin_hits >= 3:
            # Pressing against the margin: BFGS would crawl along it; the polish finishes.
            break
    rel_grad = rel_grad_of(ev)
    # Not a stationary point, and the last search ran into the margin: the margin decides.
    if (margin_hit or margin_hits) and rel_grad > 1e3 * rel_grad_tol and polish:
        ev, extra = _polish_on_margin(problem, ev, history, callback, low)
        iterations += extra
        rel_grad = rel_grad_of(ev)
    G, J = ev.G, ev.J
    rho, zeta = ev.spectral_radius, ev.min_damping_ratio
    mg = problem.margin
    # "At the margin": within 10 % of the gap to the limit (the line search halves steps).
    at_rho = rho >= mg.max_spectral_radius - 0.1 * (1.0 - mg.max_spectral_radius) - 1e-9
    at_zeta = mg.min_damping_ratio > 0 and zeta <= mg.min_damping_ratio * 1.1
    Gm = G[mask]
    at_bound = bool(np.any(np.isfinite(low) & (Gm - low <= 1e-3 * np.maximum(np.abs(Gm), np.abs(low)))))
    margin_active = bool((at_rho or at_zeta or at_bound) and rel_grad > 1e3 * rel_grad_tol)
    if margin_active and at_bound and not (at_rho or at_zeta):
        reason = (f"bound decided: a gain is at its lower bound ({', '.join(f'{g:.4g}' for g in Gm)} "
                  f"against {', '.join(f'{b:.4g}' for b in low)}); J still falls beyond it "
                  f"(relative gradient {rel_grad:.1e})")
    elif margin_active:
        which = []
        if at_rho:
            which.append(f"spectral radius {rho:.6f} at its limit {mg.max_spectral_radius}")
        if at_zeta:
            which.append(f"damping ratio {zeta:.4f} at its limit {mg.min_damping_ratio}")
        reason = (f"margin decided: {' and '.join(which)}; J still falls beyond it "
                  f"(relative gradient {rel_grad:.1e})")
    elif rel_grad > 1e3 * rel_grad_tol:
        reason = (f"not converged after {iterations} iterations (relative gradient {rel_grad:.1e}), "
                  f"spectral radius {rho:.6f}")
    else:
        reason = (f"J decided: interior minimum (relative gradient {rel_grad:.1e}), spectral radius "
                  f"{rho:.6f} inside the limit {mg.max_spectral_radius}")
    return OutputFeedbackResult(
        G=G, J=J, grad_norm=float(np.linalg.norm(ev.grad[mask])), rel_grad=rel_grad,
        iterations=iterations, spectral_radius=rho, min_damping_ratio=zeta,
        margin_active=margin_active, margin_reason=reason, elapsed_s=time.perf_counter() - t0,
        J_start=J_start, history=history,
    )


@dataclass(frozen=True)
class _GainVariables:
    """An SLSQP solve's variables: the free entries of the loop-solved gains G (Eq. 13) divided by
    their magnitude at the start ``G0`` (1 where a start gain is 0), so every variable starts at
    ±1 or 0 whatever its units (N/(m/s²), N/(m/s))."""

    G0: np.ndarray
    mask: np.ndarray
    scale: np.ndarray

    @classmethod
    def at(cls, problem: OutputFeedbackProblem, G0: np.ndarray) -> _GainVariables:
        """The variables of ``problem``'s free gains around ``G0``."""
        mask = problem.free
        return cls(G0, mask, np.where(np.abs(G0[mask]) > 0, np.abs(G0[mask]), 1.0))

    @property
    def x0(self) -> np.ndarray:
        """``G0`` as variables."""
        return self.G0[self.mask] / self.scale

    def to_G(self, x: np.ndarray) -> np.ndarray:
        """The gain matrix of variables ``x`` (the fixed entries those of ``G0``)."""
        G = self.G0.copy()
        G[self.mask] = x * self.scale
        return G

    def objective(self, problem: OutputFeedbackProblem, J_ref: float, penalty: float,
                  errors: tuple[type[BaseException], ...], label: str
                  ) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
        """``x -> (J / J_ref, dJ/dx / J_ref)`` (J of Eq. 23); a point the cost cannot be evaluated
        at (one of ``errors``: unstable, singular) scores ``penalty`` with a zero gradient, so the
        solver steps back from it. ``J_ref`` > 0; ``label`` names the solve in the progress line."""

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            try:
                ev = problem.evaluate(self.to_G(x))
            except errors:
                return penalty, np.zeros_like(x)
            report(label, problem.n_evaluations, ev.J, "evaluation")
            return ev.J / J_ref, ev.grad[self.mask] * self.scale / J_ref

        return fun


def _polish_on_margin(
    problem: OutputFeedbackProblem,
    ev0: Evaluation,
    history: list[np.ndarray],
    callback: Callable[[np.ndarray, float], None] | None,
    low: np.ndarray,
) -> tuple[Evaluation, int]:
    """Minimise J on the margin's boundary (SLSQP with the margin as inequality constraints).

    SLSQP may probe outside the margin; such probes get a large J and are never kept. Only a
    result inside the margin with lower J replaces the BFGS point.
    """
    gv = _GainVariables.at(problem, ev0.G)
    scale, to_G = gv.scale, gv.to_G
    mg = problem.margin
    fun = gv.objective(problem, abs(ev0.J), 10.0, (UnstableError,), "polish on the stability margin (SLSQP)")

    def cons(x: np.ndarray) -> np.ndarray:
        rho, zeta = problem.margin_values(to_G(x))
        out = [(mg.max_spectral_radius - rho) / max(1.0 - mg.max_spectral_radius, 1e-6)]
        if mg.min_damping_ratio > 0:
            out.append((zeta - mg.min_damping_ratio) / mg.min_damping_ratio)
        return np.asarray(out)

    x0 = gv.x0
    bounds = [(lo / sc if np.isfinite(lo) else None, None) for lo, sc in zip(low, scale, strict=True)]
    res = minimize(fun, x0, jac=True, method="SLSQP", constraints=[{"type": "ineq", "fun": cons}],
                   bounds=bounds, options={"maxiter": 100, "ftol": 1e-15})
    best = ev0
    # SLSQP may end a hair outside the margin: walk back towards x0 until inside.
    x_try = res.x
    for _ in range(30):
        if np.all(x_try * scale > low) and problem.within_margin(to_G(x_try)):
            try:
                ev = problem.evaluate(to_G(x_try))
            except UnstableError:
                break
            if ev.J < best.J:
                best = ev
                history.append(ev.G)
                if callback:
                    callback(ev.G, ev.J)
            break
        x_try = x0 + 0.999 * (x_try - x0)
    return best, int(res.nit)


# --- constrained design: stability of other closed loops as constraints ----------------------
@dataclass(frozen=True)
class Scenario:
    """Another closed loop the gains must keep stable: a perturbed model and/or scaled gains.

    The optimiser's G is the nominal loop-solved gain (``u = G V z``); its local gains are
    ``K = G (I + F_nom G)⁻¹`` (Eq. 13 inverted). The scenario applies ``S ⊙ K`` to its own model
    ``(A, B, V, F)`` and solves its own algebraic loop: ``G' = (I - (S⊙K) F)⁻¹ (S⊙K)``.

    Attributes:
        name: what the scenario is, for the report ("Ga x 2", "model k +10/... %").
        scale: S, m×p multipliers on K (ones = the designed gains).
        max_spectral_radius: the limit ``max|λ(A + B G' V)|`` must stay under.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    V: np.ndarray
    F: np.ndarray
    F_nominal: np.ndarray
    scale: np.ndarray
    max_spectral_radius: float = 1.0

    def local_gains(self, G: np.ndarray) -> np.ndarray:
        return G @ np.linalg.inv(np.eye(G.shape[1]) + self.F_nominal @ G)

    def effective_gain(self, G: np.ndarray) -> np.ndarray:
        """G' of this scenario's loop for the nominal G (class docstring)."""
        Ks = self.scale * self.local_gains(G)
        return np.linalg.solve(np.eye(Ks.shape[0]) - Ks @ self.F, Ks)

    def closed_loop(self, G: np.ndarray) -> np.ndarray:
        return self.A + self.B @ self.effective_gain(G) @ self.V

    def spectral_radius(self, G: np.ndarray) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop(G)))))

    def slack(self, G: np.ndarray) -> float:
        """``(limit - ρ)/(1 - limit)``: >= 0 inside, 0 on the limit, O(1) per (1 - limit) of ρ."""
        gap = max(1.0 - self.max_spectral_radius, 1e-6)
        return (self.max_spectral_radius - self.spectral_radius(G)) / gap


@dataclass
class ConstraintState:
    """One constraint at the result: its value, its limit and whether it holds G back."""

    name: str
    value: float
    limit: float
    active: bool


@dataclass
class ConstrainedResult:
    """Outcome of :func:`optimise_constrained`.

    Attributes:
        G, J: the gains and J at them (``G`` within every constraint when ``feasible``).
        feasible: False when no gains meet every constraint; ``reason`` names the one.
        constraints: every constraint at G (nominal margin, bounds, each scenario).
        active: names of the constraints that decide G (empty: J decided, an interior minimum).
        reason: one line saying which, with numbers.
        rounds: constrained solves (the verifier added scenarios between them).
        iterations: SLSQP iterations over all rounds.
        scenarios: the scenarios the last solve used.
        elapsed_s: wall time (s).
    """

    G: np.ndarray
    J: float
    feasible: bool
    constraints: list[ConstraintState]
    active: list[str]
    reason: str
    rounds: int
    iterations: int
    scenarios: list[Scenario]
    elapsed_s: float
    rel_grad: float = float("nan")


def constraint_values(problem: OutputFeedbackProblem, G: np.ndarray, scenarios: list[Scenario],
                       lower: np.ndarray | None) -> list[tuple[str, float, float, float]]:
    """(name, slack, value, limit) of every constraint at G; slack >= 0 means it holds."""
    mg = problem.margin
    rho, zeta = problem.margin_values(G)
    lim = min(mg.max_spectral_radius, 1.0)
    out = [("nominal spectral radius", (lim - rho) / max(1.0 - lim, 1e-6), rho, lim)]
    if mg.min_damping_ratio > 0:
        out.append(("nominal damping ratio", (zeta - mg.min_damping_ratio) / mg.min_damping_ratio, zeta,
                    mg.min_damping_ratio))
    if lower is not None:
        for idx in zip(*np.nonzero(problem.free), strict=True):
            if np.isfinite(lower[idx]):
                rel = (G[idx] - lower[idx]) / max(abs(G[idx]), abs(lower[idx]), 1e-300)
                out.append((f"G{[int(i) for i in idx]} lower bound", rel, float(G[idx]), float(lower[idx])))
    for s in scenarios:
        r = s.spectral_radius(G)
        out.append((s.name, (s.max_spectral_radius - r) / max(1.0 - s.max_spectral_radius, 1e-6), r,
                    s.max_spectral_radius))
    if problem.output_limits:
        rms_all = problem.output_rms(G)
        for o, rms, sl in zip(problem.output_limits, rms_all, problem.output_slacks(G, rms_all),
                              strict=True):
            out.append((f"RMS {o.name}", float(sl), float(rms), o.limit))
    return out


def _top_moduli(Acl: np.ndarray, q: int) -> np.ndarray:
    """The ``q`` largest eigenvalue moduli of a real matrix, one per conjugate pair, padded."""
    return _top_moduli_of(np.linalg.eigvals(Acl), q)


def _top_moduli_of(lam: np.ndarray, q: int) -> np.ndarray:
    """:func:`_top_moduli` from the eigenvalues ``lam``."""
    mod = np.sort(np.abs(lam[lam.imag >= 0]))[::-1]
    return np.pad(mod[:q], (0, max(0, q - mod.size)), constant_values=0.0)


def _top_moduli_jacobian(A: np.ndarray, B: np.ndarray, V: np.ndarray, dG: list[np.ndarray],
                         q: int) -> tuple[np.ndarray, np.ndarray]:
    """Top ``q`` moduli of ``A`` (one per conjugate pair) and their derivatives along
    ``A + B·dG_k·V`` for each direction k: ``d|λ| = Re(conj(λ)·yᴴ B dG V x / (yᴴ x))/|λ|``
    (first-order eigenvalue perturbation, right/left eigenvectors x, y)."""
    lam, X = np.linalg.eig(A)
    Y = np.linalg.inv(X).conj().T  # columns: left eigenvectors, normalised so yᴴx = 1
    upper = np.flatnonzero(lam.imag >= 0)
    order = upper[np.argsort(-np.abs(lam[upper]))][:q]
    mod = np.zeros(q)
    jac = np.zeros((q, len(dG)))
    for r, i in enumerate(order):
        li = lam[i]
        mod[r] = abs(li)
        yB = Y[:, i].conj() @ B
        Vx = V @ X[:, i]
        for k, d in enumerate(dG):
            dl = yB @ d @ Vx
            jac[r, k] = float(np.real(np.conj(li) * dl)) / max(abs(li), 1e-300)
    return mod, jac


def _slack_vector(problem: OutputFeedbackProblem, G: np.ndarray, scenarios: list[Scenario],
                  q: int = 3) -> np.ndarray:
    """The constraints as SLSQP sees them: the ``q`` largest eigenvalue moduli of each loop
    (nominal and every scenario), each under its limit, plus the nominal damping ratio.

    ρ = max|λ| has a kink wherever two eigenvalues share the largest modulus, and an SQP
    step linearised on one of them walks the other out; constraining the top few moduli
    separately lets the solver hold both (each one is smooth away from a double eigenvalue).
    """
    mg = problem.margin
    lim = min(mg.max_spectral_radius, 1.0)
    parts = [(lim - _top_moduli_of(problem.eigenvalues(G), q)) / max(1.0 - lim, 1e-6)]
    if mg.min_damping_ratio > 0:
        _rho, zeta = problem.margin_values(G)
        parts.append(np.array([(zeta - mg.min_damping_ratio) / mg.min_damping_ratio]))
    for sc in scenarios:
        gap = max(1.0 - sc.max_spectral_radius, 1e-6)
        parts.append((sc.max_spectral_radius - _top_moduli(sc.closed_loop(G), q)) / gap)
    if problem.output_limits:
        parts.append(problem.output_slacks(G))
    return np.concatenate(parts)


def _slack_jacobian(problem: OutputFeedbackProblem, G: np.ndarray, scenarios: list[Scenario],
                    dirs: list[np.ndarray], q: int = 3) -> np.ndarray:
    """d(_slack_vector)/d(direction): eigenvalue moduli analytically, the scenarios' gain maps
    (``G -> G'``, small matrix algebra, no eigenvalues) and the damping ratio by differences."""
    mg = problem.margin
    lim = min(mg.max_spectral_radius, 1.0)
    rows = []
    _mod, jac = _top_moduli_jacobian(problem.closed_loop(G), problem.B, problem.V, dirs, q)
    rows.append(-jac / max(1.0 - lim, 1e-6))
    if mg.min_damping_ratio > 0:
        h = 1e-7
        z0 = problem.margin_values(G)[1]
        rows.append(np.array([[(problem.margin_values(G + h * d)[1] - z0) / h / mg.min_damping_ratio
                               for d in dirs]]))
    for sc in scenarios:
        Gs = sc.effective_gain(G)
        dGs = []
        for d in dirs:
            h = 1e-7 * max(float(np.max(np.abs(G))), 1e-300) / max(float(np.max(np.abs(d))), 1e-300)
            dGs.append((sc.effective_gain(G + h * d) - sc.effective_gain(G - h * d)) / (2 * h))
        _m, jac = _top_moduli_jacobian(sc.A + sc.B @ Gs @ sc.V, sc.B, sc.V, dGs, q)
        rows.append(-jac / max(1.0 - sc.max_spectral_radius, 1e-6))
    if problem.output_limits:
        if np.max(np.abs(problem.eigenvalues(G))) < 1.0:
            _rms, grads = problem.output_rms_grad(G)
            rows.append(np.array([[-float(np.sum(g * d)) / o.limit for d in dirs]
                                  for o, g in zip(problem.output_limits, grads, strict=True)]))
        else:
            rows.append(np.zeros((len(problem.output_limits), len(dirs))))
    return np.vstack(rows)


def optimise_constrained(
    problem: OutputFeedbackProblem,
    G0: np.ndarray,
    scenarios: list[Scenario],
    *,
    verify: Callable[[np.ndarray], list[Scenario]] | None = None,
    lower: np.ndarray | None = None,
    max_rounds: int = 8,
    active_tol: float = 1e-3,
    start_is_optimal: bool = False,
) -> ConstrainedResult:
    """Minimise J(G) keeping the nominal margin, ``G >= lower`` (free entries) and every
    scenario's spectral radius under its limit.

    Works for any number of gains (the free entries of ``problem.free``). Each round is an SLSQP
    solve (J's analytic gradient, Eq. A11; the constraints are the top three eigenvalue moduli of
    every loop, :func:`_slack_vector`, with gradients by first-order eigenvalue perturbation,
    :func:`_slack_jacobian`) from a feasible point, restarted while J still falls;
    ``verify(G)`` then returns scenarios the solution violates outside the current list (e.g.
    models of a large check set, or a gain scaling that an exact check found unstable), which
    are added for the next round -- an exchange method, so the solver only ever
    carries the few constraints that matter. The start: :func:`find_feasible` from ``G0``.

    A constraint is *active* when its slack is below ``active_tol`` (slack: distance to its
    limit in units of (1 - limit) for spectral radii).

    ``start_is_optimal``: ``G0`` minimises J under the problem's own constraints (margin, output
    limits, bounds); if it also meets every scenario and ``verify`` finds none violated, more
    constraints cannot move the optimum, and G0 is returned without a solve.
    """
    t0 = time.perf_counter()
    G0 = np.asarray(G0, dtype=float).reshape(problem.gain_shape)
    scen = list(scenarios)
    mask = problem.free
    low = None if lower is None else np.asarray(lower, dtype=float).reshape(problem.gain_shape)

    def feasible(G: np.ndarray, sc: list[Scenario]) -> bool:
        slack = [c[1] for c in constraint_values(problem, G, sc, low)]
        return bool(np.all(np.asarray(slack) >= 0)) and problem.within_margin(G)

    G = G0
    rounds = iterations = 0
    # (Within 1e-6 of a limit counts: G0 comes from a solver that ends on its active constraints
    # to its own tolerance, 1e-8 relative on the response limits here.)
    done = (start_is_optimal and problem.within_margin(G0)
            and all(c[1] >= -1e-6 for c in constraint_values(problem, G0, scen, low))
            and not (verify(G0) if verify else []))
    while not done:
        rounds += 1
        start, worst = find_feasible(problem, G, scen, low)
        if start is None:
            states = [ConstraintState(n, v, lim, sl < 0) for n, sl, v, lim in
                      constraint_values(problem, G, scen, low)]
            return ConstrainedResult(G, float("nan"), False, states, [w[0] for w in worst],
                                     infeasible_reason(worst),
                                     rounds, iterations, scen, time.perf_counter() - t0)
        G, nit = _slsqp(problem, start, scen, low, feasible)
        iterations += nit
        new = [s for s in (verify(G) if verify else []) if s.name not in {c.name for c in scen}]
        if not new or rounds >= max_rounds:
            break
        scen += new
    ev = problem.evaluate(G)
    states = [ConstraintState(n, v, lim, bool(sl < active_tol))
              for n, sl, v, lim in constraint_values(problem, G, scen, low)]
    active = [c.name for c in states if c.active]
    Gm = G[mask]
    rel_grad = float(np.linalg.norm(ev.grad[mask] * np.where(Gm != 0, Gm, 1.0)) / abs(ev.J))
    if active:
        reason = "constraint decided: " + "; ".join(
            f"{c.name}: {kind_of(c.name)} {c.value:.6g} at its limit {c.limit:g}" for c in states if c.active)
        reason += f" (J still falls beyond it: relative gradient {rel_grad:.1e})"
    else:
        reason = (f"J decided: interior minimum (relative gradient {rel_grad:.1e}), every constraint met "
                  "with room")
    return ConstrainedResult(G, ev.J, True, states, active, reason, rounds, iterations, scen,
                             time.perf_counter() - t0, rel_grad)


def kind_of(name: str) -> str:
    if name.startswith("RMS "):
        return "RMS"
    return "damping ratio" if "damping ratio" in name else ("gain" if "bound" in name else "spectral radius")


#: Constraints whose slack is within this (relative to the worst slack, at least absolute) of the
#: worst at the phase-one point are reported together: the max-min solve equalises the binding
#: slacks, so which of them is the smallest by 1e-11 depends on BLAS threading, not on the problem.
TIE_TOLERANCE = 1e-6

Constraint = tuple[str, float, float, float]  # (name, slack, value, limit)


def infeasible_reason(worst: Constraint | list[Constraint]) -> str:
    """One line naming the constraint(s) no gains can meet, with the best value found for each.

    ``worst`` is the tightest constraint, or the list of those tied for tightest
    (:func:`tied_tightest`); tied ones are named together, in the order the problem lists them.
    """
    tied = [worst] if isinstance(worst, tuple) else list(worst)
    if len(tied) == 1:
        name, _slack, value, limit = tied[0]
        return (f"no gains meet the margins: {name} cannot be met (best {kind_of(name)} {value:.6g} against "
                f"its limit {limit:g})")
    parts = "; ".join(f"{name} (best {kind_of(name)} {value:.6g}, limit {limit:g})"
                      for name, _slack, value, limit in tied)
    return f"no gains meet the margins: {len(tied)} constraints tie and cannot be met together: {parts}"


def tied_tightest(constraints: list[Constraint]) -> list[Constraint]:
    """The tightest constraint and every one within :data:`TIE_TOLERANCE` of it, in list order."""
    low = min(c[1] for c in constraints)
    tol = TIE_TOLERANCE * max(1.0, abs(low))
    return [c for c in constraints if c[1] <= low + tol]


def find_feasible(
    problem: OutputFeedbackProblem,
    G0: np.ndarray,
    scenarios: list[Scenario],
    lower: np.ndarray | None = None,
) -> tuple[np.ndarray | None, list[Constraint]]:
    """A G inside every constraint, near ``G0``; or None and the constraint(s) that cannot be met.

    First ``G0`` itself and ``t·G0`` for t = 2^-k (towards the passive loop); then a phase-one
    solve, ``max_{G,t} t`` with every slack >= t (SLSQP), whose best point names the worst
    constraint when t stays negative.

    Returns:
        (G, [the tightest constraint at G]) or (None, the constraints tied for tightest at the
        best point, see :func:`tied_tightest`); each is (name, slack, value, limit).
    """
    G0 = np.asarray(G0, dtype=float).reshape(problem.gain_shape)
    low = None if lower is None else np.asarray(lower, dtype=float).reshape(problem.gain_shape)

    def tightest(G: np.ndarray) -> Constraint:
        return min(constraint_values(problem, G, scenarios, low), key=lambda c: c[1])

    for k in range(41):
        Gt = G0 * 0.5**k
        w = tightest(Gt)
        if w[1] >= 0 and problem.within_margin(Gt):
            return Gt, [w]
    mask = problem.free
    scale = np.where(np.abs(G0[mask]) > 0, np.abs(G0[mask]), 1.0)

    def to_G(x: np.ndarray) -> np.ndarray:
        Gx = G0.copy()
        Gx[mask] = x * scale
        return Gx

    calls = [0]

    def cons(y: np.ndarray) -> np.ndarray:
        calls[0] += 1
        report(f"phase one: a start inside every constraint ({len(scenarios)} scenarios)", calls[0],
               unit="evaluation")
        return _slack_vector(problem, to_G(y[:-1]), scenarios) - y[-1]

    n = int(mask.sum())
    xb: list[tuple[float | None, float | None]] = [(None, None)] * n
    if low is not None:
        xb = [((lo + 1e-9 * sc) / sc if np.isfinite(lo) else None, None)
              for lo, sc in zip(low[mask], scale, strict=True)]
    best_G, best = G0, tightest(G0)
    for x_start in (G0[mask] / scale, 1e-3 * G0[mask] / scale):
        t_start = min(float(np.min(cons(np.append(x_start, 0.0)))), 0.0)
        res = minimize(lambda y: -y[-1], np.append(x_start, t_start), method="SLSQP",
                       jac=lambda y: np.append(np.zeros(n), -1.0), bounds=[*xb, (None, 1.0)],
                       constraints=[{"type": "ineq", "fun": cons}], options={"maxiter": 200, "ftol": 1e-12})
        G = to_G(res.x[:-1])
        w = tightest(G)
        if w[1] >= 0 and problem.within_margin(G):
            return G, [w]
        if w[1] > best[1]:
            best_G, best = G, w
    return None, tied_tightest(constraint_values(problem, best_G, scenarios, low))


def _slsqp(problem: OutputFeedbackProblem, G_start: np.ndarray, scen: list[Scenario], low: np.ndarray | None,
           feasible: Callable, restarts: int = 4) -> tuple[np.ndarray, int]:
    """SLSQP from a feasible ``G_start``, restarted from its (made feasible) result while that
    lowers J by more than 1e-12 relative; returns a feasible G, never worse than the start."""
    G, nit_total = G_start, 0
    J = problem.cost(G_start)
    for _ in range(restarts):
        G_new, nit = _slsqp_once(problem, G, scen, low, feasible)
        nit_total += nit
        J_new = problem.cost(G_new)
        improved = J_new < J * (1 - 1e-12)
        if J_new <= J:
            G = G_new
        if not improved:
            break
        J = J_new
    return G, nit_total


def _slsqp_once(problem: OutputFeedbackProblem, G_start: np.ndarray, scen: list[Scenario],
                low: np.ndarray | None, feasible: Callable) -> tuple[np.ndarray, int]:
    """One SLSQP solve from a feasible ``G_start``; returns a feasible G (never worse)."""
    mask = problem.free
    gv = _GainVariables.at(problem, G_start)
    scale, to_G = gv.scale, gv.to_G
    J_start = problem.cost(G_start)
    fun = gv.objective(problem, J_start, 1e3, (UnstableError, np.linalg.LinAlgError),
                       f"constrained optimum (SLSQP, {len(scen)} scenarios)")

    def cons(x: np.ndarray) -> np.ndarray:
        return _slack_vector(problem, to_G(x), scen)

    dirs = []
    for k, idx in enumerate(zip(*np.nonzero(mask), strict=True)):
        d = np.zeros_like(G_start)
        d[idx] = scale[k]
        dirs.append(d)

    def cons_jac(x: np.ndarray) -> np.ndarray:
        return _slack_jacobian(problem, to_G(x), scen, dirs)

    bounds = None
    if low is not None:
        bounds = [(lo / sc if np.isfinite(lo) else None, None)
                  for lo, sc in zip(low[mask], scale, strict=True)]
    x0 = gv.x0
    res = minimize(fun, x0, jac=True, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                   options={"maxiter": 200, "ftol": 1e-13})
    # SLSQP may end a hair outside a constraint: the largest step towards its point from the
    # feasible start that stays feasible (bisection on the step to 1e-9).

    def good(beta: float) -> bool:
        G = to_G(x0 + beta * (res.x - x0))
        if not feasible(G, scen):
            return False
        try:
            return problem.cost(G) <= J_start
        except UnstableError:
            return False

    if good(1.0):
        return to_G(res.x), int(res.nit)
    lo, hi = 0.0, 1.0
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if good(mid) else (lo, mid)
    if lo > 0:
        return to_G(x0 + lo * (res.x - x0)), int(res.nit)
    return G_start, int(res.nit)
