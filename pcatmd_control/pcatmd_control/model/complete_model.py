"""The complete building-ATMD-filter model (Eqs. 8-10) and the phase-control output feedback
(Eqs. 11-13, 15).

``z = [z_s; z_f]``: the ZOH-discretised structure (Eq. 4) and the filter's registers. The filter
input is the absolute acceleration of the ATMD's floor, ``y_sa = C_sa z_s + D_sa u`` (Eq. 5).

Two ways of closing the loop are provided:

* :meth:`CompleteModel.closed_loop` -- the paper's model, ``A + B·G·V``: the accelerometer sees the
  force of the *same* sample (``D_sa u[k]``), and the algebraic loop is solved in
  ``G = [Ga, Ga·ga] / (1 - Ga·ga·D)`` (Eq. 13). The gains are designed, and checked, on this model.
* :meth:`CompleteModel.sampled_closed_loop` -- what runs on a sampled-data controller: the sample
  taken at ``t_k`` sees the force still held from the previous step, ``D_sa u[k-1]``, so the state
  grows by ``u[k-1]``. The offline simulator and the ROS graph run this loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcatmd_control.errors import ConfigError
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.state_space import StructureModel


@dataclass(frozen=True)
class PhaseGains:
    """Eq. 12's gains of one PCA-ATMD: ``u = Ga·(v_rel + ga·y_f)``.

    Attributes:
        Ga: force per trajectory error (N·s/m, since ``e_a`` is in m/s).
        ga: amplitude ratio (s): scales the filtered acceleration (m/s²) into a velocity.
    """

    Ga: float
    ga: float

    def __post_init__(self) -> None:
        for name in ("Ga", "ga"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise ConfigError(f"gains.{name}: must be a finite number, got {v}")


#: The paper's designed gains (Sec. 4.5).
PAPER_GAINS = PhaseGains(Ga=420.7233, ga=0.9026)


@dataclass(frozen=True)
class CompleteModel:
    """Eqs. 9-10 for a structure with m ATMDs, each with its own filter on its own floor.

    Attributes:
        structure: Eqs. 3-5.
        filters: one per ATMD (same order as ``structure.system.atmds``).
        A, B, E: ``z[k+1] = A z + B u + E ẍ_g`` (Eq. 9); B has one column per ATMD.
        C, D: filtered accelerations ``y_f = C z + D u`` (Eq. 10), one row per ATMD.
        d_rv: relative-velocity rows on the complete state (Eq. 11), one per ATMD.
    """

    structure: StructureModel
    filters: tuple[IirFilter, ...]
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    D: np.ndarray
    d_rv: np.ndarray
    C_sa: np.ndarray
    D_sa: np.ndarray

    @staticmethod
    def build(structure: StructureModel, filters: IirFilter | tuple[IirFilter, ...]) -> CompleteModel:
        if isinstance(filters, IirFilter):
            filters = (filters,) * structure.system.n_atmds
        m = structure.system.n_atmds
        if len(filters) != m:
            raise ConfigError(f"filter: expected one filter per ATMD ({m}), got {len(filters)}")
        disc = structure.discrete
        ns = structure.n_states
        ss = [f.state_space() for f in filters]
        nf = sum(s.Af.shape[0] for s in ss)
        n = ns + nf
        A = np.zeros((n, n))
        B = np.zeros((n, m))
        E = np.zeros((n, 1))
        C = np.zeros((m, n))
        D = np.zeros((m, m))
        d_rv = np.zeros((m, n))
        C_sa = np.zeros((m, ns))
        D_sa = np.zeros((m, m))
        A[:ns, :ns] = disc.Ad
        B[:ns, :] = disc.Bd
        E[:ns, :] = disc.Ed
        off = ns
        for i, (atmd, s) in enumerate(zip(structure.system.atmds, ss, strict=True)):
            c_sa, d_sa = structure.absolute_acceleration(atmd.floor)
            C_sa[i], D_sa[i] = c_sa, d_sa
            k = s.Af.shape[0]
            blk = slice(off, off + k)
            # Eq. 8: the filter's input is this sample's absolute floor acceleration.
            A[blk, :ns] = np.outer(s.Bf, c_sa)
            A[blk, blk] = s.Af
            B[blk, :] = np.outer(s.Bf, d_sa)
            # Eq. 10 with the correct feed-through form: C = [Df·C_sa, Cf].
            C[i, :ns] = s.Df * c_sa
            C[i, blk] = s.Cf
            D[i, :] = s.Df * d_sa
            d_rv[i, :ns] = structure.relative_velocity_row(i)
            off += k
        return CompleteModel(structure, tuple(filters), A, B, E, C, D, d_rv, C_sa, D_sa)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_atmds(self) -> int:
        return self.B.shape[1]

    @property
    def dt(self) -> float:
        return self.structure.discrete.dt

    # --- output feedback ------------------------------------------------------------------
    def output_matrix(self) -> np.ndarray:
        """V of Eq. 13: rows ``[d_rv_1; C_1; d_rv_2; C_2; ...]`` (the 'measured' outputs)."""
        rows = []
        for i in range(self.n_atmds):
            rows += [self.d_rv[i], self.C[i]]
        return np.vstack(rows)

    def output_feedthrough(self) -> np.ndarray:
        """F with ``y = V z + F u``: only the filtered accelerations see u directly (D)."""
        F = np.zeros((2 * self.n_atmds, self.n_atmds))
        F[1::2, :] = self.D
        return F

    def phase_gain_matrix(self, gains: PhaseGains | tuple[PhaseGains, ...]) -> np.ndarray:
        """G of Eq. 13 for ``u = G·V·z``: the algebraic loop ``u = K (V z + F u)`` solved,
        ``G = (I - K F)⁻¹ K`` with ``K = blockdiag([Ga_i, Ga_i·ga_i])``. For one ATMD this is
        ``[Ga, Ga·ga] / (1 - Ga·ga·D)``."""
        K = self.local_gain_matrix(gains)
        F = self.output_feedthrough()
        loop = np.eye(self.n_atmds) - K @ F
        if abs(np.linalg.det(loop)) < 1e-12:
            raise ConfigError("gains: 1 - Ga·ga·D = 0, the algebraic loop of Eq. 13 has no solution")
        return np.linalg.solve(loop, K)

    def local_gain_matrix(self, gains: PhaseGains | tuple[PhaseGains, ...]) -> np.ndarray:
        """K = blockdiag([Ga_i, Ga_i·ga_i]): Eq. 12 acting on ``[v_rel_i; y_f_i]``."""
        gains = (gains,) if isinstance(gains, PhaseGains) else tuple(gains)
        if len(gains) != self.n_atmds:
            raise ConfigError(f"gains: expected one (Ga, ga) per ATMD ({self.n_atmds}), got {len(gains)}")
        K = np.zeros((self.n_atmds, 2 * self.n_atmds))
        for i, g in enumerate(gains):
            K[i, 2 * i] = g.Ga
            K[i, 2 * i + 1] = g.Ga * g.ga
        return K

    def gains_from_matrix(self, G: np.ndarray) -> tuple[PhaseGains, ...]:
        """Invert Eq. 13: ``K = G (I + F G)⁻¹``; for one ATMD ``Ga = G1 / (1 + G2·D)``,
        ``ga = G2 / G1`` (Eq. 15 with ``D = Df·d_sa·B_s``)."""
        G = np.atleast_2d(np.asarray(G, dtype=float))
        F = self.output_feedthrough()
        K = G @ np.linalg.inv(np.eye(2 * self.n_atmds) + F @ G)
        out = []
        for i in range(self.n_atmds):
            Ga = float(K[i, 2 * i])
            if Ga == 0:
                raise ConfigError("gains: G1 = 0 gives Ga = 0, for which ga is undefined")
            out.append(PhaseGains(Ga=Ga, ga=float(K[i, 2 * i + 1] / Ga)))
        return tuple(out)

    def closed_loop(self, gains: PhaseGains | tuple[PhaseGains, ...]) -> np.ndarray:
        """``A + B·G·V`` (the paper's closed loop, Sec. 4.5 / Appendix)."""
        return self.A + self.B @ self.phase_gain_matrix(gains) @ self.output_matrix()

    def sampled_closed_loop(self, gains: PhaseGains | tuple[PhaseGains, ...]) -> np.ndarray:
        """Closed loop of the sampled-data implementation, state ``[z; u[k-1]]``.

        The accelerometer sample at ``t_k`` is ``C_sa z_s[k] + D_sa u[k-1]`` (the held force),
        the filter takes it, and ``u[k] = K·[v_rel; y_f]`` with no algebraic loop.
        """
        K = self.local_gain_matrix(gains)
        m = self.n_atmds
        # Outputs seen at sample k as functions of [z; u_prev]: y = V z + F u_prev.
        V, F = self.output_matrix(), self.output_feedthrough()
        u_row = K @ np.hstack([V, F])  # u[k] = u_row · [z; u_prev]
        # Filter states were driven by D_sa u[k] in A/B; here they see u_prev instead.
        B_struct = np.zeros_like(self.B)
        B_struct[: self.structure.n_states] = self.B[: self.structure.n_states]
        B_filter = self.B - B_struct
        top = np.hstack([self.A, B_filter]) + B_struct @ u_row
        return np.vstack([top, u_row]) if m else top

    @staticmethod
    def spectral_radius(A_cl: np.ndarray) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(A_cl))))
