"""Continuous and zero-order-hold discrete state space of the building + ATMDs (Eqs. 3-5).

State ``z_s = [x; ẋ]`` with ``x`` ordered as in :mod:`pcatmd_control.model.building` (sliders, then
floors top-down), displacements relative to the base (m, m/s). Inputs: the control forces ``u``
(N, one per ATMD) and the base acceleration ``ẍ_g`` (m/s²).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import BuildingWithAtmds, ShearBuilding
from pcatmd_control.model.linalg import expm


@dataclass(frozen=True)
class ContinuousModel:
    """``ż = A z + B u + E ẍ_g`` (Eq. 3)."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray


@dataclass(frozen=True)
class DiscreteModel:
    """``z[k+1] = Ad z[k] + Bd u[k] + Ed ẍ_g[k]`` (Eq. 4), inputs held over ``dt`` (s)."""

    Ad: np.ndarray
    Bd: np.ndarray
    Ed: np.ndarray
    dt: float


def continuous_model(M: np.ndarray, C: np.ndarray, K: np.ndarray, b: np.ndarray) -> ContinuousModel:
    """Eq. 3 from Eq. 2's ``M ẍ + C ẋ + K x = b u - M 1 ẍ_g``.

    ``E = [0; -1]``: the ground acceleration enters every DOF with unit gain because
    ``M⁻¹·M·1 = 1``.
    """
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((n, b.shape[1])), Minv @ b])
    E = np.concatenate([np.zeros(n), -np.ones(n)]).reshape(-1, 1)
    return ContinuousModel(A, B, E)


def zoh_discretize(model: ContinuousModel, dt: float) -> DiscreteModel:
    """Zero-order-hold discretisation (Eq. 4) through one block matrix exponential.

    ``expm([[A, B, E], [0, 0, 0]]·dt) = [[Ad, Bd, Ed], [0, I, 0]]``. Unlike the paper's
    ``Bd = A⁻¹(Ad - I)B`` this needs no ``A⁻¹``, so it also holds when A is singular (kd = 0:
    a slider with no virtual spring has a free rigid-body mode).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigError(f"sample_time_s: must be > 0 s, got {dt}")
    A, B, E = model.A, model.B, model.E
    n, nu, ne = A.shape[0], B.shape[1], E.shape[1]
    big = np.zeros((n + nu + ne, n + nu + ne))
    big[:n, :n] = A
    big[:n, n : n + nu] = B
    big[:n, n + nu :] = E
    phi = expm(big * dt)
    return DiscreteModel(phi[:n, :n], phi[:n, n : n + nu], phi[:n, n + nu :], float(dt))


@dataclass(frozen=True)
class StructureModel:
    """Building + ATMDs with the output rows the controller and the evaluation need.

    Attributes:
        system: the mechanical system.
        continuous: Eq. 3.
        discrete: Eq. 4 at ``dt``.
    """

    system: BuildingWithAtmds
    continuous: ContinuousModel
    discrete: DiscreteModel

    @staticmethod
    def build(system: BuildingWithAtmds, dt: float) -> StructureModel:
        M, C, K = system.matrices()
        cont = continuous_model(M, C, K, system.force_locations())
        return StructureModel(system, cont, zoh_discretize(cont, dt))

    @property
    def n_dof(self) -> int:
        return self.system.n_dof

    @property
    def n_states(self) -> int:
        return 2 * self.system.n_dof

    def displacement_row(self, floor: int) -> np.ndarray:
        """Row selecting floor ``floor``'s displacement relative to the base (m)."""
        row = np.zeros(self.n_states)
        row[self.system.floor_dof(floor)] = 1.0
        return row

    def velocity_row(self, floor: int) -> np.ndarray:
        row = np.zeros(self.n_states)
        row[self.n_dof + self.system.floor_dof(floor)] = 1.0
        return row

    def stroke_row(self, i: int = 0) -> np.ndarray:
        """Row giving ATMD i's stroke ``x_d - x_j`` (m)."""
        return np.concatenate([self.system.relative_vector(i), np.zeros(self.n_dof)])

    def relative_velocity_row(self, i: int = 0) -> np.ndarray:
        """``d_rv`` restricted to z_s (Eq. 11): ATMD i's velocity relative to its floor (m/s)."""
        return np.concatenate([np.zeros(self.n_dof), self.system.relative_vector(i)])

    def absolute_acceleration(self, floor: int) -> tuple[np.ndarray, np.ndarray]:
        """``(C_sa, D_sa)`` of Eq. 5: ``ÿ_abs = C_sa z_s + D_sa u`` (m/s²) for ``floor``.

        ``C_sa = d_sa A_s`` and ``D_sa = d_sa B_s``; the base acceleration cancels because the
        relative acceleration carries ``-ẍ_g`` and the absolute adds ``+ẍ_g``.
        """
        d_sa = self.velocity_row(floor)
        return d_sa @ self.continuous.A, d_sa @ self.continuous.B


def bare_frame_model(building: ShearBuilding, dt: float) -> tuple[ContinuousModel, DiscreteModel]:
    """Eqs. 3-4 for a frame without any ATMD (the 'slider locked' uncontrolled specimen)."""
    ms = building.mass_matrix()
    cont = continuous_model(
        ms, building.damping_matrix(), building.stiffness_matrix(), np.zeros((building.n_floors, 0))
    )
    return cont, zoh_discretize(cont, dt)
