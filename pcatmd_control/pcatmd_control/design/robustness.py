"""The model-error set of a robust design: perturbed specimens, the check set, batched stability.

A point of the error set is ``u ∈ [-1, 1]^p``, one coordinate per uncertain parameter with a
non-zero range in :class:`~pcatmd_control.config.robustness_config.RobustnessSpec`: each storey
stiffness, each floor mass, then per ATMD its kd, cd and mass (md and mi by one factor). The
parameter is ``nominal·(1 + u·pct/100)``.

The set is *checked*, not bounded: on its corners (all ``2^p`` when that is at most
``max_corners``, else that many distinct random corners) and ``random_samples`` uniform points,
seeded. Why not a guaranteed bound: the discrete model depends on the masses and stiffnesses
through ``M⁻¹`` and a matrix exponential, so a guaranteed statement (a real structured singular
value bound, or one Lyapunov matrix for a polytope) needs an over-bounding linear-fractional
model and LMI solvers, and is conservative; on these models the spectral radius peaks at corners
(the paper's gains fail at the corner k +10 %, m -10 %, kd -10 %, cd -10 %, mass +5 %, which
2,000 random samples miss). ``pcatmd design --check-robustness N`` is the independent Monte Carlo
check.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pcatmd_control.config.robustness_config import RobustnessSpec
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.output_feedback import discrete_damping_ratios
from pcatmd_control.design.stability import stable_range
from pcatmd_control.model.complete_model import PhaseGains


@dataclass(frozen=True)
class Perturbation:
    """Multipliers on a specimen's parameters (1.0 = nominal).

    Attributes:
        storey_stiffness, floor_mass: one per storey / floor, first floor first.
        atmd_stiffness, atmd_damping, atmd_mass: one per ATMD (mass: md and mi together).
    """

    storey_stiffness: tuple[float, ...]
    floor_mass: tuple[float, ...]
    atmd_stiffness: tuple[float, ...]
    atmd_damping: tuple[float, ...]
    atmd_mass: tuple[float, ...]

    def apply(self, specimen: Specimen) -> Specimen:
        """The perturbed specimen (same filter, sample time, weights and gains)."""
        b = specimen.system.building
        building = dataclasses.replace(
            b,
            storey_stiffnesses=tuple(k * f for k, f in zip(b.storey_stiffnesses, self.storey_stiffness,
                                                           strict=True)),
            floor_masses=tuple(m * f for m, f in zip(b.floor_masses, self.floor_mass, strict=True)),
        )
        atmds = tuple(
            dataclasses.replace(a, stiffness=a.stiffness * fk, damping=a.damping * fc,
                                slider_mass=a.slider_mass * fm, inertial_mass=a.inertial_mass * fm)
            for a, fk, fc, fm in zip(specimen.system.atmds, self.atmd_stiffness, self.atmd_damping,
                                     self.atmd_mass, strict=True)
        )
        system = dataclasses.replace(specimen.system, building=building, atmds=atmds)
        return dataclasses.replace(specimen, system=system)

    def as_dict(self) -> dict[str, list[float]]:
        """Percent deviations, rounded to 0.01 %, by parameter group."""
        return {k: [round(100.0 * (f - 1.0), 2) for f in getattr(self, k)] for k in self.__dataclass_fields__}

    def describe(self) -> str:
        """One line, e.g. ``k +10/+10/+10 %, m -10/-10/-10 %, kd -10 %, cd -10 %, mass +5 %``."""
        short = {"storey_stiffness": "k", "floor_mass": "m", "atmd_stiffness": "kd", "atmd_damping": "cd",
                 "atmd_mass": "mass"}
        parts = []
        for key, pct in self.as_dict().items():
            if any(pct):
                parts.append(f"{short[key]} " + "/".join(f"{p:+g}" for p in pct) + " %")
        return ", ".join(parts) or "nominal"


@dataclass(frozen=True)
class ErrorSet:
    """The box of model errors of a :class:`RobustnessSpec` on one specimen (module docstring)."""

    spec: RobustnessSpec
    n_floors: int
    n_atmds: int

    @staticmethod
    def of(specimen: Specimen, spec: RobustnessSpec | None = None) -> ErrorSet:
        return ErrorSet(spec or specimen.design.robustness, specimen.system.building.n_floors,
                        specimen.system.n_atmds)

    def _widths(self) -> np.ndarray:
        s, N, m = self.spec, self.n_floors, self.n_atmds
        return 0.01 * np.concatenate([
            np.full(N, s.storey_stiffness_pct), np.full(N, s.floor_mass_pct),
            np.full(m, s.atmd_stiffness_pct), np.full(m, s.atmd_damping_pct), np.full(m, s.atmd_mass_pct),
        ])

    @property
    def n_parameters(self) -> int:
        """p: the uncertain parameters with a non-zero range."""
        return int(np.count_nonzero(self._widths()))

    def perturbation(self, u: np.ndarray) -> Perturbation:
        """The model at ``u ∈ [-1, 1]^p``."""
        w = self._widths()
        full = np.zeros(w.size)
        full[w > 0] = np.asarray(u, dtype=float)
        f = 1.0 + full * w
        N, m = self.n_floors, self.n_atmds
        cut = np.cumsum([N, N, m, m])
        groups = np.split(f, cut)
        return Perturbation(*(tuple(float(x) for x in g) for g in groups))

    def corners(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """Corners of the box (rows of ±1): all, or ``max_corners`` distinct random ones."""
        p = self.n_parameters
        if p == 0:
            return np.zeros((0, 0))
        if 2**p <= self.spec.max_corners:
            return np.array(list(itertools.product((-1.0, 1.0), repeat=p)))
        rng = rng or np.random.default_rng(self.spec.seed)
        seen: set[bytes] = set()
        rows: list[np.ndarray] = []
        while len(rows) < self.spec.max_corners:
            c = rng.choice((-1.0, 1.0), size=p)
            if c.tobytes() not in seen:
                seen.add(c.tobytes())
                rows.append(c)
        return np.array(rows).reshape(len(rows), p)  # (0, p) with max_corners = 0, not (0,)

    def samples(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniform in the box (rows)."""
        return rng.uniform(-1.0, 1.0, size=(n, self.n_parameters))

    def check_points(self) -> np.ndarray:
        """The design's check set: corners, then ``random_samples`` uniform points (seeded)."""
        rng = np.random.default_rng(self.spec.seed)
        if self.n_parameters == 0:
            return np.zeros((0, 0))
        return np.vstack([self.corners(rng), self.samples(self.spec.random_samples, rng)])


@dataclass(frozen=True)
class ModelStack:
    """Complete models (Eqs. 9-10) of many perturbed specimens, stacked for batched eigenvalues.

    Attributes:
        A (k×n×n), B (k×n×m), V (k×p×n), F (k×p×m): each model's plant and measurements.
        points: (k×q) the error-set points the models came from.
        perturbations: the models' multipliers, same order.
    """

    A: np.ndarray
    B: np.ndarray
    V: np.ndarray
    F: np.ndarray
    points: np.ndarray
    perturbations: tuple[Perturbation, ...]
    dt: float

    @staticmethod
    def build(specimen: Specimen, error_set: ErrorSet, points: np.ndarray) -> ModelStack:
        perts = tuple(error_set.perturbation(u) for u in points)
        models = [p.apply(specimen).complete_model() for p in perts]
        if not models:
            n, m = specimen.complete_model().A.shape[0], specimen.system.n_atmds
            return ModelStack(np.zeros((0, n, n)), np.zeros((0, n, m)), np.zeros((0, 2 * m, n)),
                              np.zeros((0, 2 * m, m)), points, perts, specimen.dt)
        return ModelStack(
            np.stack([m.A for m in models]), np.stack([m.B for m in models]),
            np.stack([m.output_matrix() for m in models]), np.stack([m.output_feedthrough() for m in models]),
            np.asarray(points), perts, specimen.dt,
        )

    def __len__(self) -> int:
        return self.A.shape[0]

    def model(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.A[i], self.B[i], self.V[i], self.F[i]

    def closed_loops(self, K: np.ndarray) -> np.ndarray:
        """``A + B (I - K F)⁻¹ K V`` for the local gains K (m×p, Eq. 13) on every model."""
        m = K.shape[0]
        loop = np.eye(m)[None] - K[None] @ self.F
        G = np.linalg.solve(loop, np.broadcast_to(K, (len(self), *K.shape)))
        return self.A + self.B @ G @ self.V

    def eigenvalues(self, K: np.ndarray) -> np.ndarray:
        return np.linalg.eigvals(self.closed_loops(K)) if len(self) else np.zeros((0, self.A.shape[1]))

    def spectral_radii(self, K: np.ndarray) -> np.ndarray:
        """``max|λ|`` of every model's closed loop at K."""
        eigs = self.eigenvalues(K)
        return np.max(np.abs(eigs), axis=1) if len(self) else np.zeros(0)

    def margins(self, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(spectral radius, smallest damping ratio) of every model's closed loop at K.

        The damping ratio of an unstable model is reported as -1 (it has no meaning there).
        """
        eigs = self.eigenvalues(K)
        rho = np.max(np.abs(eigs), axis=1) if len(self) else np.zeros(0)
        zeta = np.array([float(np.min(discrete_damping_ratios(e, self.dt))) if r < 1 else -1.0
                         for e, r in zip(eigs, rho, strict=True)])
        return rho, zeta


def check_models(specimen: Specimen, spec: RobustnessSpec | None = None) -> ModelStack:
    """The design's check set (corners + seeded samples) as a :class:`ModelStack`."""
    es = ErrorSet.of(specimen, spec)
    return ModelStack.build(specimen, es, es.check_points())


def _db(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def gains_robustness(specimen: Specimen, gains: PhaseGains | Sequence[PhaseGains], stack: ModelStack,
                     max_pct: float = 10_000.0) -> dict:
    """Margins of one gain set (one ``(Ga, ga)`` per ATMD, N·s/m and s; one PhaseGains stands for a
    one-ATMD specimen's): gain margins (dB, down/up, exact) of each ATMD's Ga and ga on the nominal
    model, the other gains fixed, and the worst spectral radius and smallest damping ratio over the
    check set, with their models.

    ``gain_margin_db`` is keyed as the gain-scaling margins are named
    (:func:`pcatmd_control.design.gain_design.gain_scalings`): ``Ga``, ``ga`` for one ATMD,
    ``Ga[i]``, ``ga[i]`` (i from 1) for several. ``down`` is None when stable down to zero gain
    (-inf dB), ``up`` None when stable beyond ``max_pct`` (the search limit); both None with
    ``stable: false`` when the point is unstable. ``min_damping_ratio`` is taken over the models of
    the check set that are stable.
    """
    model = specimen.complete_model()
    m = model.n_atmds
    gains = (gains,) if isinstance(gains, PhaseGains) else tuple(gains)
    gm = {}
    for i in range(m):
        tag = "" if m == 1 else f"[{i + 1}]"
        for which in ("Ga", "ga"):
            # Only the ends are read: a two-point curve spares an eigenvalue problem per curve point.
            r = stable_range(model, gains, which, max_pct=max_pct, n_curve=2, atmd=i)
            down, up = r.gain_margin_db() if r.stable else (float("nan"), float("nan"))
            gm[which + tag] = {"down": _db(down), "up": _db(up), "stable": r.stable,
                               "stable_range_pct": [_db(r.lo_pct), _db(r.hi_pct)]}
    K = model.local_gain_matrix(gains)
    out: dict = {"gain_margin_db": gm}
    if len(stack):
        rho, zeta = stack.margins(K)
        stable = rho < 1.0

        def at(k: int, v: float) -> dict:
            pert = stack.perturbations[k]
            return {"value": float(v), "model": pert.describe(), "deviation_pct": pert.as_dict()}

        i = int(np.argmax(rho))
        out["worst_case_spectral_radius"] = at(i, rho[i])
        # A damping ratio means nothing on an unstable loop: the minimum is over the stable
        # models only, and says how many those are (None when there are none).
        out["min_damping_ratio"] = None
        if stable.any():
            j = int(np.flatnonzero(stable)[np.argmin(zeta[stable])])
            out["min_damping_ratio"] = {**at(j, zeta[j]), "over_stable_models": int(stable.sum()),
                                        "models": len(stack)}
        out["stable_fraction"] = float(np.mean(stable))
    else:
        out["worst_case_spectral_radius"] = out["min_damping_ratio"] = None
        out["stable_fraction"] = None
    return out


def error_set_description(specimen: Specimen, spec: RobustnessSpec, stack: ModelStack) -> dict:
    """What was checked: the ranges, how many corners and samples, and what kind of check."""
    es = ErrorSet.of(specimen, spec)
    p = es.n_parameters
    n_corners = min(2**p, spec.max_corners) if p else 0
    return {
        **spec.as_dict(),
        "n_parameters": p,
        "models_checked": len(stack),
        "corners_checked": n_corners,
        "all_corners": bool(p and 2**p <= spec.max_corners),
        "kind": "sampled: corners + seeded uniform samples (not a guaranteed bound; docs/design.md)",
    }


def draw_models(specimen: Specimen, n: int, seed: int, spec: RobustnessSpec | None = None) -> ModelStack:
    """``n`` models drawn uniformly from the error set (a Monte Carlo check, independent of the
    design's check set when ``seed`` differs from ``design.robustness.seed``)."""
    es = ErrorSet.of(specimen, spec)
    points = es.samples(n, np.random.default_rng(seed)) if es.n_parameters else np.zeros((n, 0))
    return ModelStack.build(specimen, es, points)


def stability_fractions(specimen: Specimen, stack: ModelStack, gains: dict[str, PhaseGains]) -> dict:
    """Per gain set: fraction of ``stack``'s models with a Schur-stable loop, and the worst one."""
    model = specimen.complete_model()
    out: dict = {}
    for name, g in gains.items():
        rho = stack.spectral_radii(model.local_gain_matrix(g))
        i = int(np.argmax(rho)) if rho.size else 0
        out[name] = {
            "stable_fraction": float(np.mean(rho < 1.0)) if rho.size else None,
            "stable_count": int(np.sum(rho < 1.0)),
            "worst_spectral_radius": float(rho[i]) if rho.size else None,
            "worst_model": stack.perturbations[i].describe() if rho.size else None,
            "spectral_radius": rho,
        }
    return out
