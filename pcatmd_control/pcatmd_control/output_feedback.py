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
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import LinAlgWarning, matrix_balance, solve_discrete_lyapunov
from scipy.optimize import minimize

from .errors import ConfigError, UnstableError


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


def _lyapunov_pair(Acl: np.ndarray, Qbar: np.ndarray, Z0: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve ``Aclᵀ H Acl - H + Qbar = 0`` (Eq. A9) and ``Acl L Aclᵀ - L + Z0 = 0`` (Eq. A10).

    The states are first rescaled by a diagonal balancing ``Acl = D Ab D⁻¹`` (filter registers
    in companion form differ from the structure's by many decades); then through the
    eigen-decomposition ``Ab = W Λ W⁻¹``: ``(WᵀHbW)_ij = (WᵀQbW)_ij / (1 - λiλj)``, O(n³), one
    decomposition for both equations. If W is ill-conditioned (nearly defective loop) or the
    residual is poor, the Kronecker ("direct") solve is used. scipy's default ("bilinear") method
    maps λ = -1 to s = 0 and loses accuracy when a pole nears -1, which happens on the paper's
    model at large Ga.

    Returns:
        H, L and the smallest eigenvalue of the balanced ``Hb = D H D`` relative to its largest
        (same inertia as H; negative means H is not positive semi-definite).
    """
    Ab, (d, _perm) = matrix_balance(Acl, permute=False, separate=True)
    Qb = d[:, None] * Qbar * d[None, :]
    Zb = Z0 / d[:, None] / d[None, :]
    Hb = Lb = None
    lam, W = np.linalg.eig(Ab)
    if np.linalg.cond(W) < 1e8:
        Winv = np.linalg.inv(W)
        den = 1.0 - np.outer(lam, lam)
        Hb = np.real(Winv.T @ ((W.T @ Qb @ W) / den) @ Winv)
        Lb = np.real(W @ ((Winv @ Zb @ Winv.T) / den) @ W.T)
        nq = max(np.linalg.norm(Qb), 1e-300)
        nz = max(np.linalg.norm(Zb), 1e-300)
        if not (np.linalg.norm(Ab.T @ Hb @ Ab - Hb + Qb) < 1e-9 * nq
                and np.linalg.norm(Ab @ Lb @ Ab.T - Lb + Zb) < 1e-9 * nz):
            Hb = Lb = None
    if Hb is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LinAlgWarning)
            Hb = solve_discrete_lyapunov(Ab.T, Qb, method="direct")
            Lb = solve_discrete_lyapunov(Ab, Zb, method="direct")
    Hb = 0.5 * (Hb + Hb.T)
    Lb = 0.5 * (Lb + Lb.T)
    h_eig = np.linalg.eigvalsh(Hb)
    h_rel = float(h_eig[0] / max(abs(h_eig[-1]), 1e-300))
    H = Hb / d[:, None] / d[None, :]
    L = d[:, None] * Lb * d[None, :]
    return H, L, h_rel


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


class OutputFeedbackProblem:
    """``min_G tr(H Z0)`` for ``z[k+1] = (A + B G V) z`` (Eqs. A7-A11).

    Args:
        A: n×n, B: n×m, V: p×n, Q: n×n (symmetric PSD), R: m×m (symmetric PD), Z0: n×n PSD.
        free: boolean m×p mask of the entries of G that are optimised (default: all).
        margin: the stability margin every accepted iterate keeps.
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
        self.n_evaluations = 0

    @property
    def gain_shape(self) -> tuple[int, int]:
        return (self.B.shape[1], self.V.shape[0])

    def closed_loop(self, G: np.ndarray) -> np.ndarray:
        return self.A + self.B @ G @ self.V

    def margin_values(self, G: np.ndarray) -> tuple[float, float]:
        """(spectral radius, smallest damping ratio or nan) of ``A + BGV``."""
        eigs = np.linalg.eigvals(self.closed_loop(G))
        rho = float(np.max(np.abs(eigs)))
        if self.margin.dt:
            zeta = float(np.min(discrete_damping_ratios(eigs, self.margin.dt))) if rho < 1 else -1.0
        else:
            zeta = float("nan")
        return rho, zeta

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
        rho, zeta = self.margin_values(G)
        if not rho < 1.0:
            raise UnstableError(f"gains: closed loop A+BGV has spectral radius {rho:.6f} >= 1")
        K = G @ self.V
        Qbar = self.Q + K.T @ self.R @ K
        H, L, h_rel = _lyapunov_pair(Acl, Qbar, self.Z0)
        res = float(np.linalg.norm(Acl.T @ H @ Acl - H + Qbar) / max(np.linalg.norm(Qbar), 1e-300))
        if h_rel < -1e-8 or res > 1e-6:
            raise UnstableError(
                f"gains: Lyapunov solution H not positive semi-definite (relative min eig {h_rel:.3g}, "
                f"residual {res:.1e}): too close to the stability boundary"
            )
        J = float(np.trace(H @ self.Z0))
        BH = self.B.T @ H
        VLVt = self.V @ L @ self.V.T
        grad = 2.0 * ((self.R + BH @ self.B) @ G @ VLVt + BH @ self.A @ L @ self.V.T)
        return Evaluation(G, J, grad, H, L, rho, zeta, res)

    def cost(self, G: np.ndarray) -> float:
        return self.evaluate(G).J


def optimise_output_feedback(
    problem: OutputFeedbackProblem,
    G0: np.ndarray,
    *,
    rel_grad_tol: float = 1e-9,
    max_iter: int = 300,
    polish: bool = True,
    callback: Callable[[np.ndarray, float], None] | None = None,
) -> OutputFeedbackResult:
    """Minimise J from ``G0`` keeping every iterate inside ``problem.margin``.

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

    def to_G(x: np.ndarray) -> np.ndarray:
        G = G0.copy()
        G[mask] = x * scale
        return G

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
            gn = max(np.linalg.norm(g), 1e-300)
            d = -g * min(0.01 * abs(J) / gn**2, 0.1 / gn)
        t, accepted, margin_hit = 1.0, False, False
        for _ in range(50):
            x_new = x + t * d
            if problem.within_margin(to_G(x_new)):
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
        if callback:
            callback(history[-1], J)
        if stalls >= 3 or margin_hits >= 3:
            # Pressing against the margin: BFGS would crawl along it; the polish finishes.
            break
    rel_grad = rel_grad_of(ev)
    # Not a stationary point, and the last search ran into the margin: the margin decides.
    if (margin_hit or margin_hits) and rel_grad > 1e3 * rel_grad_tol and polish:
        ev, extra = _polish_on_margin(problem, ev, history, callback)
        iterations += extra
        rel_grad = rel_grad_of(ev)
    G, J = ev.G, ev.J
    rho, zeta = ev.spectral_radius, ev.min_damping_ratio
    mg = problem.margin
    # "At the margin": within 10 % of the gap to the limit (the line search halves steps).
    at_rho = rho >= mg.max_spectral_radius - 0.1 * (1.0 - mg.max_spectral_radius) - 1e-9
    at_zeta = mg.min_damping_ratio > 0 and zeta <= mg.min_damping_ratio * 1.1
    margin_active = bool((at_rho or at_zeta) and rel_grad > 1e3 * rel_grad_tol)
    if margin_active:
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


def _polish_on_margin(
    problem: OutputFeedbackProblem,
    ev0: Evaluation,
    history: list[np.ndarray],
    callback: Callable[[np.ndarray, float], None] | None,
) -> tuple[Evaluation, int]:
    """Minimise J on the margin's boundary (SLSQP with the margin as inequality constraints).

    SLSQP may probe outside the margin; such probes get a large J and are never kept. Only a
    result inside the margin with lower J replaces the BFGS point.
    """
    mask = problem.free
    G = ev0.G
    J = ev0.J
    scale = np.where(np.abs(G[mask]) > 0, np.abs(G[mask]), 1.0)
    mg = problem.margin

    def to_G(x: np.ndarray) -> np.ndarray:
        Gx = G.copy()
        Gx[mask] = x * scale
        return Gx

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        try:
            ev = problem.evaluate(to_G(x))
        except UnstableError:
            return 10.0, np.zeros_like(x)
        return ev.J / abs(J), ev.grad[mask] * scale / abs(J)

    def cons(x: np.ndarray) -> np.ndarray:
        rho, zeta = problem.margin_values(to_G(x))
        out = [(mg.max_spectral_radius - rho) / max(1.0 - mg.max_spectral_radius, 1e-6)]
        if mg.min_damping_ratio > 0:
            out.append((zeta - mg.min_damping_ratio) / mg.min_damping_ratio)
        return np.asarray(out)

    x0 = G[mask] / scale
    res = minimize(fun, x0, jac=True, method="SLSQP", constraints=[{"type": "ineq", "fun": cons}],
                   options={"maxiter": 100, "ftol": 1e-15})
    best = ev0
    # SLSQP may end a hair outside the margin: walk back towards x0 until inside.
    x_try = res.x
    for _ in range(30):
        if problem.within_margin(to_G(x_try)):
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
