"""Full-state discrete LQR ATMD, the paper's comparison controller (Sec. 4.6).

Plant: the ZOH structure + ATMD model (Eq. 4, no filter), ``u[k] = -K·z_s[k]`` with every
state measured. Weights: ``Q = q_scale·Q_s`` with Q_s the structure weight of Sec. 4.5 (``w·ks``
on floor displacements, ``w·ms`` on floor velocities, none on the slider), R as for the
PCA-ATMD. The paper "adjusted the LQR so that the H2 norms of the structural responses are
identical with the PCA-ATMD"; :func:`matched_lqr` picks ``q_scale`` so that the H2 norm from
ground acceleration to the roof's absolute acceleration (see :mod:`.frequency_response`)
equals the PCA-ATMD's.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_are

from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.gain_design import structure_state_weight
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_control.model.state_space import StructureModel


@dataclass(frozen=True)
class LqrDesign:
    """A full-state LQR ATMD.

    Attributes:
        K: m × n_s state-feedback gain (N per state unit), ``u = -K z_s``.
        q_scale: multiplier on Sec. 4.5's structure weight.
        h2: H2 norm, ground acceleration -> roof absolute acceleration (discrete, see
            :func:`pcatmd_control.model.frequency_response.h2_norm`).
        h2_target: the PCA-ATMD's H2 norm it was matched to.
    """

    K: np.ndarray
    q_scale: float
    h2: float
    h2_target: float


def lqr_gain(specimen: Specimen, q_scale: float = 1.0, structure: StructureModel | None = None) -> np.ndarray:
    """K of ``u[k] = -K z_s[k]`` minimising ``Σ q_scale·zᵀQ_s z + uᵀRu`` (discrete Riccati)."""
    if not (np.isfinite(q_scale) and q_scale > 0):
        raise PcatmdError(f"lqr q_scale: must be > 0, got {q_scale}")
    sm = structure or specimen.structure_model()
    A, B = sm.discrete.Ad, sm.discrete.Bd
    Q = q_scale * structure_state_weight(specimen, sm)
    R = specimen.design.control_weight_R * np.eye(B.shape[1])
    # scipy's ordered QZ fails now and then: on a building of 1e6 kg (|B| ~ 1e-9) unless the input
    # is scaled to |B·s| = 1 (u = s·v; P is the same), and on the 3-storey frame at high q_scale
    # when it is. So the problem as posed first, then scaled.
    s = 1.0 / max(float(np.linalg.norm(B)), np.finfo(float).tiny)
    P = None
    errors: list[Exception] = []
    for scale in (1.0, s):
        try:
            P = solve_discrete_are(A, B * scale, Q, R * scale * scale)
            break
        except (ValueError, np.linalg.LinAlgError) as err:
            errors.append(err)
    if P is None:
        first_error = errors[0]
        raise PcatmdError(f"lqr: the discrete Riccati equation has no usable solution at q_scale "
                          f"{q_scale:g} ({str(first_error).splitlines()[0]})") from first_error
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def matched_lqr(specimen: Specimen, pca_gains: PhaseGains) -> LqrDesign:
    """LQR whose roof-absolute-acceleration H2 norm equals the PCA-ATMD's at ``pca_gains``.

    ``q_scale`` is scanned on ``log10(q_scale)`` in [-6, 8] (the H2 norm of the acceleration
    first falls with more structural weight, then rises again as the LQR trades acceleration
    for displacement), and the first crossing of the target is refined by bisection. If the
    target is out of reach, the scale with the smallest H2 norm is used.
    """
    from pcatmd_control.model.frequency_response import h2_norm, lqr_case, pca_case

    sm = specimen.structure_model()
    target = h2_norm(pca_case(specimen, pca_gains), "acc")

    def h2_at(log_q: float) -> float:
        return h2_norm(lqr_case(specimen, lqr_gain(specimen, 10.0**log_q, sm), sm), "acc")

    def h2_or_inf(log_q: float) -> float:
        # With several ATMDs scipy's ordered QZ fails at some large weights: skip those grid points.
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", LinAlgWarning)
                return h2_at(log_q)
        except PcatmdError:
            return float("inf")

    grid = np.linspace(-6.0, 8.0, 29)
    h = np.array([h2_or_inf(q) for q in grid])
    if not np.any(np.isfinite(h)):
        raise PcatmdError("lqr: the discrete Riccati equation has no usable solution at any q_scale "
                          "in 1e-6..1e8")
    below = np.flatnonzero(h <= target)
    if below.size == 0 or below[0] == 0:
        q = float(grid[int(np.argmin(h))]) if below.size == 0 else float(grid[0])
    else:
        lo, hi = float(grid[below[0] - 1]), float(grid[below[0]])
        while hi - lo > 1e-7:
            mid = 0.5 * (lo + hi)
            if h2_or_inf(mid) > target:
                lo = mid
            else:
                hi = mid
        q = 0.5 * (lo + hi)
    K = lqr_gain(specimen, 10.0**q, sm)
    return LqrDesign(K, 10.0**q, h2_norm(lqr_case(specimen, K, sm), "acc"), target)
