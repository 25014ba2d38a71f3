"""Decentralised static output feedback on the PCA-ATMD's local sensors: the "same sensors" baseline.

Each ATMD i sees only what a PCA-ATMD unit sees on its floor j(i): the floor's absolute
acceleration ``ÿ_j`` (Eq. 5, ``C_sa z_s + D_sa u``) and its own stroke ``s_i`` and stroke velocity
``ṡ_i`` (the motor's encoder), and commands

    u_i = k_a,i·ÿ_j + k_s,i·s_i + k_v,i·ṡ_i          (N; gains N/(m/s²), N/m, N·s/m)

so the gain matrix is block diagonal: no unit uses another's measurement. The acceleration is the
unfiltered sampled value (the loop is linear and noise-free, as the LQR rows are); its feed-through
``D_sa u`` closes an algebraic loop, solved as the PCA-ATMD's Eq. 13 does:
``u = (I − K D)⁻¹ K C z_s = F z_s``, so every design is simulated exactly as a state feedback
``u = −K_eq z_s`` with ``K_eq = −F`` (the simulator's ``lqr`` case). (The simulator reports a floor's
acceleration at t_k with the previous step's command, ``C_sa z_s[k] + D_sa u[k−1]``; the law sees
``D_sa u[k]``, as the PCA-ATMD's design model does.)

The 3m gains minimise the LQR's discrete cost (Sec. 4.5's weights,
:func:`pcatmd_control.design.lqr.lqr_gain`):
``J = Σ q·z_sᵀ Q_s z_s + uᵀ R u`` under white ground acceleration, ``J = tr(P Ed Edᵀ)`` with
``P = A_clᵀ P A_cl + q Q_s + Fᵀ R F``, ``A_cl = Ad + Bd F``; gradient
``∂J/∂F = 2 (R F + Bdᵀ P A_cl) L`` with ``L = A_cl L A_clᵀ + Ed Edᵀ``, chained to K by
``dF = M dK (C + D F)``, ``M = (I − K D)⁻¹``, and kept to the diagonal blocks. BFGS in gains scaled
by each unit's moving mass and the first mode (dimensionless, order 1), from the passive device
(K = 0, stable) or a warm start; a step that leaves the unit circle costs +∞ and the line search
backs off.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.gain_design import structure_state_weight
from pcatmd_control.design.output_feedback import SchurLoop
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.state_space import StructureModel
from scipy.optimize import minimize

#: The local measurements of one unit, in the order of a gain row.
MEASUREMENTS = ("floor_abs_accel", "stroke", "stroke_velocity")


@dataclass(frozen=True)
class LocalFeedback:
    """A decentralised static output feedback design.

    Attributes:
        gains: (m, 3) per unit ``[k_a (N·s²/m), k_s (N/m), k_v (N·s/m)]`` on :data:`MEASUREMENTS`.
        lqr_gain: (m, n_s) the equivalent ``K_eq`` of ``u = −K_eq z_s`` (the simulator's ``lqr`` case).
        q_scale: the weight on Sec. 4.5's structure weight.
        cost: J at the optimum (:class:`CostProblem`, in the weights' units: J of strain + kinetic energy).
        spectral_radius: largest |eigenvalue| of the closed loop (< 1).
    """

    gains: np.ndarray
    lqr_gain: np.ndarray
    q_scale: float
    cost: float
    spectral_radius: float


def local_measurements(sm: StructureModel) -> tuple[np.ndarray, np.ndarray]:
    """``(C, D)`` of ``y = C z_s + D u``: per unit the rows of :data:`MEASUREMENTS`, (3m × n_s), (3m × m)."""
    rows_c, rows_d = [], []
    m = sm.system.n_atmds
    for i, a in enumerate(sm.system.atmds):
        c_sa, d_sa = sm.absolute_acceleration(a.floor)
        rows_c += [c_sa, sm.stroke_row(i), sm.relative_velocity_row(i)]
        rows_d += [np.atleast_1d(d_sa).reshape(m), np.zeros(m), np.zeros(m)]
    return np.vstack(rows_c), np.vstack(rows_d)


def block_gain(gains: np.ndarray) -> np.ndarray:
    """(m, 3m) block-diagonal gain of ``u = K y`` from the (m, 3) per-unit gains."""
    m = gains.shape[0]
    K = np.zeros((m, 3 * m))
    for i in range(m):
        K[i, 3 * i:3 * i + 3] = gains[i]
    return K


def state_gain(gains: np.ndarray, C: np.ndarray, D: np.ndarray) -> np.ndarray:
    """F of ``u = F z_s`` for ``u = K (C z_s + D u)``: ``(I − K D)⁻¹ K C``."""
    K = block_gain(gains)
    I_m = np.eye(K.shape[0])
    return np.linalg.solve(I_m - K @ D, K @ C)


def _scales(specimen: Specimen) -> np.ndarray:
    """Per unit the gain that is 1 in the search: moving mass × (1, ω1², ω1)."""
    w1 = 2.0 * np.pi * float(specimen.system.building.natural_frequencies_hz()[0])
    return np.array([[mt, mt * w1 * w1, mt * w1] for mt in
                     (a.slider_mass + a.inertial_mass for a in specimen.system.atmds)])


@dataclass(frozen=True)
class CostProblem:
    """The discrete weighted H2 cost of the module docstring at one ``q_scale``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    W: np.ndarray

    @staticmethod
    def build(specimen: Specimen, q_scale: float, sm: StructureModel | None = None) -> CostProblem:
        if not (np.isfinite(q_scale) and q_scale > 0):
            raise PcatmdError(f"local feedback q_scale: must be > 0, got {q_scale}")
        sm = sm or specimen.structure_model()
        C, D = local_measurements(sm)
        m = sm.discrete.Bd.shape[1]
        return CostProblem(sm.discrete.Ad, sm.discrete.Bd, C, D,
                           q_scale * structure_state_weight(specimen, sm),
                           specimen.design.control_weight_R * np.eye(m), sm.discrete.Ed @ sm.discrete.Ed.T)

    def state_cost(self, F: np.ndarray) -> tuple[float, np.ndarray | None, SchurLoop | None]:
        """``(J, P, loop)`` of ``u = F z_s`` (``loop``: A_cl's one factorisation, O(n³), for
        the adjoint solve too); J = +∞ (P None) outside the unit circle."""
        Acl = self.A + self.B @ F
        if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1.0 - 1e-12:
            return float("inf"), None, None
        loop = SchurLoop(Acl)
        P = loop.solve_adjoint(self.Q + F.T @ self.R @ F)  # A_clᵀ P A_cl − P + Q + FᵀRF = 0
        return float(np.trace(P @ self.W)), P, loop

    def cost(self, gains: np.ndarray) -> tuple[float, np.ndarray]:
        """``(J, ∂J/∂gains)`` of the (m, 3) local gains (module docstring); (+∞, 0) if unstable."""
        m = gains.shape[0]
        K = block_gain(gains)
        try:
            Minv = np.linalg.inv(np.eye(m) - K @ self.D)
        except np.linalg.LinAlgError:
            return float("inf"), np.zeros_like(gains)
        F = Minv @ K @ self.C
        J, P, loop = self.state_cost(F)
        if P is None or loop is None:
            return float("inf"), np.zeros_like(gains)
        Acl = self.A + self.B @ F
        L = loop.solve(self.W)  # A_cl L A_clᵀ − L + W = 0
        dF = 2.0 * (self.R @ F + self.B.T @ P @ Acl) @ L
        dK = Minv.T @ dF @ (self.C + self.D @ F).T
        return J, np.array([dK[i, 3 * i:3 * i + 3] for i in range(m)])


def local_sof(specimen: Specimen, q_scale: float, sm: StructureModel | None = None,
              start: np.ndarray | None = None) -> LocalFeedback:
    """The decentralised static output feedback minimising the LQR's cost at ``q_scale`` (module
    docstring), from ``start`` ((m, 3) gains; default 0: the passive devices)."""
    sm = sm or specimen.structure_model()
    prob = CostProblem.build(specimen, q_scale, sm)
    m = prob.B.shape[1]
    scale = _scales(specimen)
    x0 = np.zeros(3 * m) if start is None else (np.asarray(start, float) / scale).ravel()
    J0, _ = prob.cost(x0.reshape(m, 3) * scale)
    if not np.isfinite(J0):
        raise PcatmdError("local feedback: the start gains do not give a stable closed loop")

    def scaled(x: np.ndarray) -> tuple[float, np.ndarray]:
        J, g = prob.cost(x.reshape(m, 3) * scale)
        return J / J0, (g * scale).ravel() / J0

    res = minimize(scaled, x0, jac=True, method="BFGS", options={"gtol": 1e-7, "maxiter": 2000})
    x = res.x if np.isfinite(res.fun) and res.fun <= 1.0 else x0
    gains = x.reshape(m, 3) * scale
    F = state_gain(gains, prob.C, prob.D)
    rho = float(np.max(np.abs(np.linalg.eigvals(prob.A + prob.B @ F))))
    return LocalFeedback(gains, -F, float(q_scale), prob.cost(gains)[0], rho)


def describe(design: LocalFeedback, floors: Sequence[int]) -> str:
    """One line: each unit's three gains."""
    return "; ".join(f"floor {f}: k_a {g[0]:.3g}, k_s {g[1]:.3g}, k_v {g[2]:.3g}"
                     for f, g in zip(floors, design.gains, strict=True))
