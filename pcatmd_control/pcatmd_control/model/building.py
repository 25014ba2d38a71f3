"""N-floor shear building carrying ATMDs: mass, damping and stiffness matrices (Eqs. 1-2).

Degree-of-freedom order follows the paper: ``x = [x_d(1..m), x_N, ..., x_1]`` -- the ATMD slider
displacements first, then the floors from the top down (Eq. 1 orders ``x_s = [x_N ... x_1]``).
All displacements are relative to the shaking table (base). Units: kg, N/m, N·s/m.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.linalg import eigh_generalized


def _positive_vector(name: str, values: Sequence[float]) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size == 0:
        raise ConfigError(f"{name}: needs at least one value")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: every value must be a finite number, got {list(arr)}")
    if np.any(arr <= 0):
        raise ConfigError(f"{name}: every value must be > 0, got {list(arr)}")
    return arr


@dataclass(frozen=True)
class Atmd:
    """One active tuned mass damper (a ball-screw slider with no physical spring or dashpot).

    Attributes:
        floor: floor it stands on, 1 = first floor, N = roof.
        slider_mass: md, the moving slider (kg).
        inertial_mass: mi, equivalent mass of the rotating parts (kg); it acts on the slider's
            motion *relative* to the floor (Eq. 2: ``M = mi·dᵀd + diag(md, ms)``).
        stiffness: kd, the motor's virtual spring (N/m); 0 allowed (no virtual spring).
        damping: cd, the motor's virtual damper (N·s/m); 0 allowed.
    """

    floor: int
    slider_mass: float
    inertial_mass: float
    stiffness: float
    damping: float

    def __post_init__(self) -> None:
        for name in ("slider_mass", "inertial_mass", "stiffness", "damping"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ConfigError(f"atmd.{name}: must be a finite number, got {value}")
        if self.slider_mass <= 0:
            raise ConfigError(f"atmd.slider_mass: must be > 0 kg, got {self.slider_mass}")
        if self.inertial_mass < 0:
            raise ConfigError(f"atmd.inertial_mass: must be >= 0 kg, got {self.inertial_mass}")
        if self.stiffness < 0:
            raise ConfigError(f"atmd.stiffness: must be >= 0 N/m, got {self.stiffness}")
        if self.damping < 0:
            raise ConfigError(f"atmd.damping: must be >= 0 N·s/m, got {self.damping}")

    @property
    def moving_mass(self) -> float:
        """md + mi (kg): the mass the virtual spring and damper act on (Eq. 16)."""
        return self.slider_mass + self.inertial_mass

    @staticmethod
    def tuned(
        floor: int,
        slider_mass: float,
        inertial_mass: float,
        frequency_hz: float,
        damping_ratio: float,
    ) -> Atmd:
        """ATMD whose virtual spring/damper give ``frequency_hz`` and ``damping_ratio`` on md+mi.

        ``kd = (md+mi)·ω²``, ``cd = 2·ζ·(md+mi)·ω`` (Table 2's frequency ratio / damping ratio).
        """
        m = slider_mass + inertial_mass
        omega = 2.0 * np.pi * frequency_hz
        return Atmd(floor, slider_mass, inertial_mass, m * omega**2, 2.0 * damping_ratio * m * omega)


@dataclass(frozen=True)
class Damping:
    """Structural damping of the bare frame.

    ``kind="modal"``: ``ratios`` gives ζ per mode (classical damping, one value per mode or one
    value for all). ``kind="rayleigh"``: ``ratios = (ζ1, ζ2)`` matched at modes ``modes``.
    """

    kind: str = "modal"
    ratios: tuple[float, ...] = (0.003,)
    modes: tuple[int, int] = (1, 2)

    def __post_init__(self) -> None:
        if self.kind not in ("modal", "rayleigh"):
            raise ConfigError(f"building.damping.kind: must be 'modal' or 'rayleigh', got {self.kind!r}")
        ratios = np.asarray(self.ratios, dtype=float)
        # ζ >= 1 is an overdamped frame: no resonance for an ATMD to act on, and J's minimum
        # there has negative gains (ζ = 1.5 gives Ga = -9.7), so refuse it here.
        if ratios.size == 0 or not np.all(np.isfinite(ratios)) or np.any(ratios < 0) or np.any(ratios >= 1):
            plain = [float(x) for x in ratios]
            raise ConfigError(f"building.damping_ratios: every ratio must be in [0, 1), got {plain}")


@dataclass(frozen=True)
class ShearBuilding:
    """Bare N-floor shear frame (Eq. 1), floors listed bottom-up as a user reads a table.

    Attributes:
        floor_masses: kg, ``[m1, ..., mN]`` (first floor first, roof last).
        storey_stiffnesses: N/m, ``[k1, ..., kN]`` (k1 ties the first floor to the base).
        damping: structural damping model.
    """

    floor_masses: tuple[float, ...]
    storey_stiffnesses: tuple[float, ...]
    damping: Damping = field(default_factory=Damping)

    def __post_init__(self) -> None:
        m = _positive_vector("building.floor_masses", self.floor_masses)
        k = _positive_vector("building.storey_stiffnesses", self.storey_stiffnesses)
        if m.size != k.size:
            raise ConfigError(
                f"building.storey_stiffnesses: expected {m.size} values (one per floor), got {k.size}"
            )
        object.__setattr__(self, "floor_masses", tuple(float(x) for x in m))
        object.__setattr__(self, "storey_stiffnesses", tuple(float(x) for x in k))
        ratios = np.asarray(self.damping.ratios, dtype=float)
        if self.damping.kind == "modal" and ratios.size not in (1, m.size):
            raise ConfigError(
                f"building.damping.ratios: expected 1 or {m.size} modal ratios, got {ratios.size}"
            )
        if self.damping.kind == "rayleigh":
            if ratios.size != 2:
                raise ConfigError(f"building.damping.ratios: Rayleigh needs 2 ratios, got {ratios.size}")
            if not all(1 <= i <= m.size for i in self.damping.modes) or len(set(self.damping.modes)) != 2:
                raise ConfigError(
                    f"building.damping.modes: two different modes in 1..{m.size}, got {self.damping.modes}"
                )

    @property
    def n_floors(self) -> int:
        return len(self.floor_masses)

    # Matrices in the paper's order (top floor first).
    def mass_matrix(self) -> np.ndarray:
        """ms (kg), top floor first."""
        return np.diag(self.floor_masses[::-1])

    def stiffness_matrix(self) -> np.ndarray:
        """ks (N/m), top floor first: storey i joins floor i to floor i-1 (floor 0 = base)."""
        n = self.n_floors
        k_bottom_up = np.zeros((n, n))
        for i, ki in enumerate(self.storey_stiffnesses):
            k_bottom_up[i, i] += ki
            if i > 0:
                k_bottom_up[i - 1, i - 1] += ki
                k_bottom_up[i, i - 1] -= ki
                k_bottom_up[i - 1, i] -= ki
        return k_bottom_up[::-1, ::-1].copy()

    def modes(self) -> tuple[np.ndarray, np.ndarray]:
        """Undamped modes: ``(omega (rad/s), phi)``, phi mass-normalised, columns = modes."""
        w2, phi = eigh_generalized(self.stiffness_matrix(), self.mass_matrix())
        return np.sqrt(w2), phi

    def natural_frequencies_hz(self) -> np.ndarray:
        """Natural frequencies (Hz), ascending (Table 1: 1.429 / 5.054 / 7.273 Hz)."""
        return self.modes()[0] / (2.0 * np.pi)

    def modal_participation_pct(self) -> np.ndarray:
        """Effective modal mass of each mode as % of the total mass (Table 1: 79.0/11.3/9.7 %)."""
        _, phi = self.modes()
        ms = self.mass_matrix()
        gamma = phi.T @ ms @ np.ones(self.n_floors)  # phi mass-normalised -> effective mass = gamma²
        return 100.0 * gamma**2 / np.trace(ms)

    def damping_matrix(self) -> np.ndarray:
        """cs (N·s/m), top floor first: classical modal or Rayleigh damping."""
        ms, ks = self.mass_matrix(), self.stiffness_matrix()
        omega, phi = self.modes()
        ratios = np.asarray(self.damping.ratios, dtype=float)
        if self.damping.kind == "modal":
            zeta = np.broadcast_to(ratios, omega.shape)
            # c = M Φ diag(2ζω) Φᵀ M for mass-normalised Φ.
            return ms @ phi @ np.diag(2.0 * zeta * omega) @ phi.T @ ms
        i, j = (m - 1 for m in self.damping.modes)
        wi, wj = omega[i], omega[j]
        a0, a1 = np.linalg.solve(np.array([[1 / (2 * wi), wi / 2], [1 / (2 * wj), wj / 2]]), ratios)
        return a0 * ms + a1 * ks

    def with_top_mass_added(self, floor: int, mass: float) -> ShearBuilding:
        """Same frame with ``mass`` (kg) added to ``floor`` (1..N): e.g. a slider locked to it."""
        masses = list(self.floor_masses)
        masses[floor - 1] += mass
        return replace(self, floor_masses=tuple(masses))


@dataclass(frozen=True)
class BuildingWithAtmds:
    """The augmented (N + m)-DOF system of Eq. 2: the frame plus m ATMDs."""

    building: ShearBuilding
    atmds: tuple[Atmd, ...]

    def __post_init__(self) -> None:
        if len(self.atmds) == 0:
            raise ConfigError("atmd: at least one ATMD is needed")
        n = self.building.n_floors
        for a in self.atmds:
            if not isinstance(a.floor, int | np.integer) or not 1 <= a.floor <= n:
                raise ConfigError(f"atmd.floor: must be an integer in 1..{n}, got {a.floor}")

    @property
    def n_dof(self) -> int:
        return self.building.n_floors + len(self.atmds)

    @property
    def n_atmds(self) -> int:
        return len(self.atmds)

    def floor_dof(self, floor: int) -> int:
        """Index in ``x`` of floor ``floor`` (1..N): ATMDs first, then top floor down."""
        return self.n_atmds + (self.building.n_floors - floor)

    def relative_vector(self, i: int) -> np.ndarray:
        """d of ATMD i (Eq. 2): ``d·x = x_d - x_j`` (slider displacement relative to its floor)."""
        d = np.zeros(self.n_dof)
        d[i] = 1.0
        d[self.floor_dof(self.atmds[i].floor)] = -1.0
        return d

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(M, C, K)`` of Eq. 2 (kg, N·s/m, N/m)."""
        nf, na = self.building.n_floors, self.n_atmds
        M = np.zeros((self.n_dof, self.n_dof))
        C = np.zeros_like(M)
        K = np.zeros_like(M)
        s = slice(na, na + nf)
        M[s, s] = self.building.mass_matrix()
        C[s, s] = self.building.damping_matrix()
        K[s, s] = self.building.stiffness_matrix()
        for i, a in enumerate(self.atmds):
            d = self.relative_vector(i)
            M[i, i] += a.slider_mass
            M += a.inertial_mass * np.outer(d, d)
            C += a.damping * np.outer(d, d)
            K += a.stiffness * np.outer(d, d)
        return M, C, K

    def force_locations(self) -> np.ndarray:
        """b (Eq. 2), one column per ATMD: ``b = -dᵀ``. The control force u pushes the floor
        forward and the slider back (action/reaction), so ``u > 0`` decelerates ``x_d - x_j``."""
        return np.column_stack([-self.relative_vector(i) for i in range(self.n_atmds)])

    def with_atmds_locked(self) -> ShearBuilding:
        """The uncontrolled reference: every slider locked to its floor (mi then never moves,
        md rides on the floor). This is the paper's 'w/o control' specimen."""
        b = self.building
        for a in self.atmds:
            b = b.with_top_mass_added(a.floor, a.slider_mass)
        return b
