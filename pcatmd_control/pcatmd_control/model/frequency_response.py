"""Frequency responses, H2 norms and the ATMD's phase (paper Figs. 10-12), all discrete-time.

Each case is a closed loop ``z[k+1] = A z + E ẍ_g`` at the sample time Δt (s) with output rows
for the roof displacement relative to the base (m) and the roof absolute acceleration (m/s²).
The FRF is ``H(ω) = C (e^{jωΔt} I - A)⁻¹ E`` per (m/s²) of ground acceleration.

H2 norm used throughout (and by :func:`pcatmd_control.design.lqr.matched_lqr`): the discrete norm
``‖H‖₂ = sqrt(tr(C P Cᵀ))`` with ``A P Aᵀ - P + E Eᵀ = 0``, i.e. the root-sum-square of the
sampled response to one sample of unit ground acceleration held for Δt (equivalently the RMS
response to white ground acceleration of unit variance per sample).

Cases:
* ``uncontrolled``: slider locked to its floor (:meth:`BuildingWithAtmds.with_atmds_locked`),
  the paper's "w/o control" specimen;
* ``passive``: the ATMD with its virtual spring and damper only, ``u = 0``;
* ``pca``: the paper-model closed loop ``A + B·G·V`` at given gains (Eq. 13);
* ``lqr``: full-state LQR ``u = -K z_s`` on the structure + ATMD.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgWarning
from scipy.optimize import minimize_scalar

from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.output_feedback import solve_stein
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_control.model.state_space import StructureModel, bare_frame_model

CASE_LABELS = {
    "uncontrolled": "uncontrolled (slider locked)",
    "passive": "passive TMD (u = 0)",
    "pca": "PCA-ATMD",
    "lqr": "LQR ATMD (H2-matched)",
}


@dataclass(frozen=True)
class LoopCase:
    """One closed loop driven by ground acceleration.

    Attributes:
        name: case key (see :data:`CASE_LABELS`).
        A, E: ``z[k+1] = A z + E ẍ_g``.
        C_disp: roof displacement relative to the base (m).
        C_acc: roof absolute acceleration (m/s²), control feed-through folded in.
        C_stroke: ATMD stroke ``x_d - x_j`` (m); None without a moving ATMD.
        C_floor: displacement of the ATMD's floor (m); None without a moving ATMD.
        dt: sample time (s).
    """

    name: str
    A: np.ndarray
    E: np.ndarray
    C_disp: np.ndarray
    C_acc: np.ndarray
    C_stroke: np.ndarray | None
    C_floor: np.ndarray | None
    dt: float


def uncontrolled_case(specimen: Specimen) -> LoopCase:
    b = specimen.system.with_atmds_locked()
    cont, disc = bare_frame_model(b, specimen.dt)
    n = b.n_floors
    roof = 0  # top floor first
    c_disp = np.zeros(2 * n)
    c_disp[roof] = 1.0
    # Relative acceleration row of A plus ẍ_g: the E entry (-1) cancels the base term.
    c_acc = cont.A[n + roof].copy()
    return LoopCase("uncontrolled", disc.Ad, disc.Ed, c_disp, c_acc, None, None, specimen.dt)


def _structure_rows(specimen: Specimen, sm: StructureModel
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    roof = specimen.system.building.n_floors
    c_sa, d_sa = sm.absolute_acceleration(roof)
    return (sm.displacement_row(roof), c_sa, d_sa, sm.stroke_row(0),
            sm.displacement_row(specimen.atmd.floor))


def passive_case(specimen: Specimen, structure: StructureModel | None = None) -> LoopCase:
    sm = structure or specimen.structure_model()
    disc = sm.discrete
    c_disp, c_sa, _d, c_st, c_fl = _structure_rows(specimen, sm)
    return LoopCase("passive", disc.Ad, disc.Ed, c_disp, c_sa, c_st, c_fl, specimen.dt)


def pca_case(specimen: Specimen, gains: PhaseGains) -> LoopCase:
    model = specimen.complete_model()
    GV = model.phase_gain_matrix(gains) @ model.output_matrix()
    n, ns = model.n_states, model.structure.n_states

    def pad(row: np.ndarray) -> np.ndarray:
        out = np.zeros(n)
        out[:ns] = row
        return out

    c_disp, c_sa, d_sa, c_st, c_fl = _structure_rows(specimen, model.structure)
    c_acc = pad(c_sa) + (d_sa @ GV)
    return LoopCase("pca", model.A + model.B @ GV, model.E, pad(c_disp), c_acc, pad(c_st), pad(c_fl),
                    specimen.dt)


def lqr_case(specimen: Specimen, K: np.ndarray, structure: StructureModel | None = None) -> LoopCase:
    sm = structure or specimen.structure_model()
    disc = sm.discrete
    c_disp, c_sa, d_sa, c_st, c_fl = _structure_rows(specimen, sm)
    K = np.atleast_2d(K)
    return LoopCase("lqr", disc.Ad - disc.Bd @ K, disc.Ed, c_disp, c_sa - d_sa @ K, c_st, c_fl, specimen.dt)


def frf(case: LoopCase, f_hz: np.ndarray, output: str = "acc") -> np.ndarray:
    """Complex FRF per (m/s²) of ground acceleration: ``output`` = "disp" (m), "acc" (m/s²),
    "stroke" (m) or "floor" (m, the ATMD's floor)."""
    C = {"disp": case.C_disp, "acc": case.C_acc, "stroke": case.C_stroke, "floor": case.C_floor}[output]
    if C is None:
        raise ValueError(f"case {case.name!r} has no {output!r} output")
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    # Diagonalise once: H = (C W) diag(1/(z - λ)) (W⁻¹ E).
    lam, W = np.linalg.eig(case.A)
    cw = C @ W
    we = np.linalg.solve(W, case.E[:, 0])
    z = np.exp(1j * 2 * np.pi * f_hz * case.dt)
    return (cw * we) @ (1.0 / (z[None, :] - lam[:, None]))


def h2_norm(case: LoopCase, output: str = "acc") -> float:
    """Discrete H2 norm ground acceleration -> ``output`` (module docstring); ``inf`` for a loop
    with a pole on or outside the unit circle (an undamped building: the norm is unbounded, and
    the Lyapunov solve would return a finite number from a singular system)."""
    C = case.C_disp if output == "disp" else case.C_acc
    if float(np.max(np.abs(np.linalg.eigvals(case.A)))) >= 1.0 - 1e-12:
        return math.inf
    with warnings.catch_warnings():
        # Ill-conditioned near the unit circle: scipy's warning (with its file path) is no message
        # for a user; a result that is not a finite, non-negative variance means unbounded.
        warnings.simplefilter("ignore", LinAlgWarning)
        P = solve_stein(case.A, case.E @ case.E.T)
    var = float(C @ P @ C)
    if not math.isfinite(var) or var < -1e-12 * max(1.0, abs(var)):
        return math.inf
    return float(np.sqrt(max(var, 0.0)))


def peak(case: LoopCase, output: str = "acc", f_lo: float = 0.1, f_hi: float = 20.0) -> tuple[float, float]:
    """(peak |H|, frequency in Hz) on [f_lo, f_hi], a dense grid refined around its maximum."""
    f = np.geomspace(f_lo, f_hi, 3000)
    mag = np.abs(frf(case, f, output))
    i = int(np.argmax(mag))
    a, b = f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]
    res = minimize_scalar(lambda x: -abs(frf(case, np.array([x]), output)[0]), bounds=(a, b),
                          method="bounded", options={"xatol": 1e-7})
    if -res.fun > mag[i]:
        return float(-res.fun), float(res.x)
    return float(mag[i]), float(f[i])


def atmd_phase_deg(case: LoopCase, f_hz: np.ndarray) -> np.ndarray:
    """Phase (deg, in (-180, 180]) of the ATMD's stroke ``x_d - x_j`` relative to its floor's
    absolute displacement ``x_j + x_g`` (Fig. 12; Sec. 3: the stroke should lag the structure
    by 90°, so the relative velocity is in anti-phase with the floor's absolute acceleration).
    The ground displacement per unit ground acceleration is ``x_g = -1/ω²``."""
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    xg = -1.0 / (2 * np.pi * f_hz) ** 2
    return np.degrees(np.angle(frf(case, f_hz, "stroke") / (frf(case, f_hz, "floor") + xg)))


def all_cases(specimen: Specimen, pca_gains: PhaseGains,
              lqr_K: np.ndarray | None = None) -> dict[str, LoopCase]:
    """The four cases of Figs. 10-12 (LQR only if ``lqr_K`` is given)."""
    cases = {
        "uncontrolled": uncontrolled_case(specimen),
        "passive": passive_case(specimen),
        "pca": pca_case(specimen, pca_gains),
    }
    if lqr_K is not None:
        cases["lqr"] = lqr_case(specimen, lqr_K)
    return cases


def response_table(cases: dict[str, LoopCase]) -> dict[str, dict[str, float]]:
    """Per case: H2 norms and FRF peaks of roof displacement and roof absolute acceleration."""
    out = {}
    for name, c in cases.items():
        pd, fd = peak(c, "disp")
        pa, fa = peak(c, "acc")
        out[name] = {
            "h2_disp": h2_norm(c, "disp"), "h2_acc": h2_norm(c, "acc"),
            "peak_disp": pd, "peak_disp_hz": fd, "peak_acc": pa, "peak_acc_hz": fa,
        }
    return out
