"""Optimal passive tuning: the baseline an active damper must beat (pure: no rclpy).

A passive tuned mass damper is the same slider with a real spring ``kd`` and dashpot ``cd`` and no
active force (u = 0). Its fair tuning is the one that minimises the same stationary cost the active
design minimises, under the same excitation: white-noise ground acceleration (Sec. 4.5's design
excitation, ``E = [0; -1]`` of Eq. 3). This module gives

- the closed-form optima of a TMD on an undamped one-degree-of-freedom primary:
  Den Hartog's for a harmonic force on the primary (Den Hartog 1956, *Mechanical Vibrations*,
  4th ed., Sec. 3.3) and Warburton's for white-noise base acceleration with the primary's
  displacement as the cost (Warburton 1982, *Earthquake Eng. Struct. Dyn.* 10:381-401, Table I);
- the numerical optimum of the frequency and damping ratio of every device of a building with any
  number of them, on the continuous-time H2 cost ``trace(Q P)`` with ``A P + P Aᵀ + E Eᵀ = 0``.

A device is tuned through its moving mass ``md + mi`` as :meth:`Atmd.tuned` does (Table 2's
frequency and damping ratios): ``kd = (md + mi)·ω²``, ``cd = 2·ζ·(md + mi)·ω``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import solve_continuous_lyapunov
from scipy.optimize import minimize

from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Atmd, BuildingWithAtmds
from pcatmd_control.model.state_space import continuous_model


@dataclass(frozen=True)
class Tuning:
    """One passive device's tuning.

    Attributes:
        frequency_hz: the device's own frequency ``sqrt(kd / (md + mi)) / 2π`` (Hz).
        damping_ratio: ``cd / (2·(md + mi)·ω)`` (-).
    """

    frequency_hz: float
    damping_ratio: float


@dataclass(frozen=True)
class ClosedFormOptimum:
    """A closed-form optimum on a one-degree-of-freedom primary.

    Attributes:
        frequency_ratio: device frequency over the primary's own frequency ``sqrt(k/m)`` (-).
        damping_ratio: the device's damping ratio (-).
    """

    frequency_ratio: float
    damping_ratio: float


def _mass_ratio(mass_ratio: float) -> float:
    mu = float(mass_ratio)
    if not (np.isfinite(mu) and 0.0 < mu < 1.0):
        raise ConfigError(f"mass ratio: must be in (0, 1), got {mass_ratio}")
    return mu


def den_hartog_optimum(mass_ratio: float) -> ClosedFormOptimum:
    """Den Hartog's optimum for a harmonic force on an undamped primary: ``f = 1/(1+μ)``,
    ``ζ = sqrt(3μ / (8(1+μ)³))`` (μ = device mass over primary mass)."""
    mu = _mass_ratio(mass_ratio)
    return ClosedFormOptimum(1.0 / (1.0 + mu), float(np.sqrt(3.0 * mu / (8.0 * (1.0 + mu) ** 3))))


def warburton_optimum(mass_ratio: float) -> ClosedFormOptimum:
    """Warburton's optimum for white-noise base acceleration, minimising the undamped primary's
    mean-square displacement relative to the base: ``f = sqrt(1 - μ/2)/(1+μ)``,
    ``ζ = sqrt(μ(1 - μ/4) / (4(1+μ)(1 - μ/2)))``."""
    mu = _mass_ratio(mass_ratio)
    f = np.sqrt(1.0 - mu / 2.0) / (1.0 + mu)
    zeta = np.sqrt(mu * (1.0 - mu / 4.0) / (4.0 * (1.0 + mu) * (1.0 - mu / 2.0)))
    return ClosedFormOptimum(float(f), float(zeta))


def tuned_system(system: BuildingWithAtmds, tunings: Sequence[Tuning]) -> BuildingWithAtmds:
    """``system`` with device i's spring and dashpot set from ``tunings[i]`` on its moving mass."""
    if len(tunings) != system.n_atmds:
        raise ConfigError(f"tunings: expected {system.n_atmds} (one per device), got {len(tunings)}")
    atmds = tuple(Atmd.tuned(a.floor, a.slider_mass, a.inertial_mass, t.frequency_hz, t.damping_ratio)
                  for a, t in zip(system.atmds, tunings, strict=True))
    return replace(system, atmds=atmds)


def tuning_of(atmd: Atmd) -> Tuning:
    """The frequency (Hz) and damping ratio of ``atmd``'s spring and dashpot on its moving mass."""
    m = atmd.moving_mass
    omega = np.sqrt(atmd.stiffness / m)
    zeta = atmd.damping / (2.0 * m * omega) if omega > 0 else float("inf")
    return Tuning(float(omega / (2.0 * np.pi)), float(zeta))


def energy_weight(system: BuildingWithAtmds, weight: float = 1.0) -> np.ndarray:
    """Sec. 4.5's Q on the state ``[x; ẋ]`` of Eq. 3: ``w·(xsᵀ ks xs + ẋsᵀ ms ẋs)`` over the
    frame's floors only (zeros on the sliders): twice the frame's strain plus kinetic energy (J)."""
    b = system.building
    n, na = system.n_dof, system.n_atmds
    Q = np.zeros((2 * n, 2 * n))
    s = slice(na, n)
    Q[s, s] = weight * b.stiffness_matrix()
    v = slice(n + na, 2 * n)
    Q[v, v] = weight * b.mass_matrix()
    return Q


def displacement_weight(system: BuildingWithAtmds, floor: int) -> np.ndarray:
    """Q picking floor ``floor``'s displacement relative to the base: ``x_floor²`` (m²)."""
    row = np.zeros(2 * system.n_dof)
    row[system.floor_dof(floor)] = 1.0
    return np.outer(row, row)


def h2_cost(system: BuildingWithAtmds, Q: np.ndarray) -> float:
    """``trace(Q P)``: the stationary mean of ``zᵀ Q z`` of the passive system (u = 0) under
    white-noise ground acceleration of unit two-sided intensity (Eq. 3; ``P`` the state covariance,
    ``A P + P Aᵀ + E Eᵀ = 0``). ``inf`` when the system is not asymptotically stable."""
    return _cost_and_gradient(system, Q, gradient=False)[0]


def _cost_and_gradient(system: BuildingWithAtmds, Q: np.ndarray, gradient: bool = True
                       ) -> tuple[float, np.ndarray]:
    """:func:`h2_cost` and its gradient in ``(log f_i, log ζ_i)`` of every device i.

    With ``Aᵀ L + L A + Q = 0``, ``dJ = 2·trace(L dA P)``; a device's spring and dashpot enter A
    as ``dK = dk·d dᵀ``, ``dC = dc·d dᵀ`` (Eq. 2), and ``kd ∝ f²``, ``cd ∝ ζ f``."""
    M, C, K = system.matrices()
    cont = continuous_model(M, C, K, system.force_locations())
    n = system.n_dof
    grad = np.zeros(2 * system.n_atmds)
    if np.max(np.linalg.eigvals(cont.A).real) >= 0.0:
        return float("inf"), grad
    P = solve_continuous_lyapunov(cont.A, -cont.E @ cont.E.T)
    cost = float(np.trace(Q @ P))
    if not gradient:
        return cost, grad
    L = solve_continuous_lyapunov(cont.A.T, -Q)
    Minv = np.linalg.inv(M)
    for i, a in enumerate(system.atmds):
        d = system.relative_vector(i)
        Md = Minv @ d  # dA's lower rows: -M⁻¹ d dᵀ (times dk on x, dc on ẋ)
        # 2·trace(L dA P) with dA = [[0, 0], [-Md dᵀ·dk, -Md dᵀ·dc]]
        Lr = L[:, n:]  # L's columns meeting dA's rows
        w = Lr @ Md  # (2n,)
        on_x = -2.0 * float(w @ (P[:n, :].T @ d))  # per unit dk
        on_v = -2.0 * float(w @ (P[n:, :].T @ d))  # per unit dc
        grad[2 * i] = on_x * 2.0 * a.stiffness + on_v * a.damping
        grad[2 * i + 1] = on_v * a.damping
    return cost, grad


@dataclass(frozen=True)
class PassiveOptimum:
    """The optimally tuned passive system and how it was found.

    Attributes:
        system: the building with every device's spring and dashpot at the optimum.
        tunings: per device, its frequency (Hz) and damping ratio.
        cost: the H2 cost at the optimum (units of Q times m²/s³ per unit white-noise intensity).
        start_cost: the cost at the start (the devices as given, or the closed-form start).
        evaluations: cost evaluations the search took.
    """

    system: BuildingWithAtmds
    tunings: tuple[Tuning, ...]
    cost: float
    start_cost: float
    evaluations: int


def warburton_start(system: BuildingWithAtmds) -> tuple[Tuning, ...]:
    """A start for the search: every device tuned by Warburton's formula to the frame's first mode,
    its mass ratio the device's moving mass over the first mode's modal mass as seen at the device's
    floor (mode shape normalised to 1 there)."""
    b = system.building
    omega, phi = b.modes()
    out = []
    for a in system.atmds:
        j = b.n_floors - a.floor  # ks and ms are top floor first
        shape = phi[:, 0] / phi[j, 0]
        modal_mass = float(shape @ b.mass_matrix() @ shape)
        opt = warburton_optimum(min(a.moving_mass / modal_mass, 0.5))
        out.append(Tuning(opt.frequency_ratio * omega[0] / (2.0 * np.pi), opt.damping_ratio))
    return tuple(out)


def optimal_passive(system: BuildingWithAtmds, Q: np.ndarray, start: Sequence[Tuning] | None = None,
                    *, gtol: float = 1e-10, progress: Callable[[int, float], None] | None = None
                    ) -> PassiveOptimum:
    """The frequency and damping ratio of every device minimising :func:`h2_cost` with weight ``Q``.

    The search runs on ``log f`` and ``log ζ`` (both stay positive) by BFGS with the exact gradient
    (:func:`_cost_and_gradient`) from ``start`` (default :func:`warburton_start`), on the cost
    relative to the start's, to a gradient norm ``gtol``. ``progress(evaluations, cost)`` is called
    every 20 evaluations."""
    start = tuple(start) if start is not None else warburton_start(system)
    x0 = np.log([v for t in start for v in (t.frequency_hz, t.damping_ratio)])
    count = [0]

    def tunings(x: np.ndarray) -> tuple[Tuning, ...]:
        e = np.exp(x)
        return tuple(Tuning(float(e[2 * i]), float(e[2 * i + 1])) for i in range(system.n_atmds))

    c0 = h2_cost(tuned_system(system, start), Q)
    if not np.isfinite(c0):
        raise ConfigError("passive tuning: the start tuning leaves the system unstable")

    def cost(x: np.ndarray) -> tuple[float, np.ndarray]:
        count[0] += 1
        c, g = _cost_and_gradient(tuned_system(system, tunings(x)), Q)
        if progress is not None and count[0] % 20 == 0:
            progress(count[0], c)
        if not np.isfinite(c):
            return 1e300, np.zeros_like(x)
        return c / c0, g / c0

    res = minimize(cost, x0, jac=True, method="BFGS", options={"gtol": gtol, "maxiter": 2000})
    best = tunings(res.x)
    return PassiveOptimum(tuned_system(system, best), best, h2_cost(tuned_system(system, best), Q), c0,
                          count[0])


def stroke_weight(system: BuildingWithAtmds, i: int) -> np.ndarray:
    """Q picking device i's stroke ``x_d − x_floor`` (m²): ``trace(Q P)`` is its mean square."""
    row = np.concatenate([system.relative_vector(i), np.zeros(system.n_dof)])
    return np.outer(row, row)


def stroke_rms(system: BuildingWithAtmds, intensity: float) -> np.ndarray:
    """Every device's stationary RMS stroke (m) under white ground acceleration of two-sided
    intensity ``intensity`` (m²/s³; G0/2 for a one-sided PSD G0)."""
    return np.array([np.sqrt(intensity * h2_cost(system, stroke_weight(system, i)))
                     for i in range(system.n_atmds)])


def optimal_passive_limited(system: BuildingWithAtmds, Q: np.ndarray, stroke_rms_m: float, intensity: float,
                            start: Sequence[Tuning] | None = None) -> PassiveOptimum:
    """:func:`optimal_passive` subject to every device's RMS stroke at most ``stroke_rms_m`` (m)
    under white ground acceleration of two-sided intensity ``intensity`` (m²/s³): the passive
    optimum the hardware can make, as the active design imposes ``peak_factor·σ_stroke ≤
    stroke_peak_m`` (:mod:`pcatmd_control.design.response_limits`). The unconstrained optimum when it keeps
    the limit; else SLSQP on ``log f``, ``log ζ`` from it, the constraints
    ``1 − σ_i²/σ_max² ≥ 0`` with their exact gradients (:func:`_cost_and_gradient` on
    :func:`stroke_weight`). ConfigError when no tuning keeps the limit."""
    if not (np.isfinite(stroke_rms_m) and stroke_rms_m > 0 and np.isfinite(intensity) and intensity > 0):
        raise ConfigError(f"passive tuning: the RMS stroke limit ({stroke_rms_m}) and the excitation "
                          f"intensity ({intensity}) must be positive")
    free = optimal_passive(system, Q, start)
    if np.all(stroke_rms(free.system, intensity) <= stroke_rms_m * (1.0 + 1e-9)):
        return free
    m = system.n_atmds
    x0 = np.log([v for t in free.tunings for v in (t.frequency_hz, t.damping_ratio)])
    c0 = free.cost
    Qs = [stroke_weight(system, i) * (intensity / stroke_rms_m**2) for i in range(m)]
    count = [0]

    def at(x: np.ndarray) -> BuildingWithAtmds:
        e = np.exp(x)
        return tuned_system(system, [Tuning(float(e[2 * i]), float(e[2 * i + 1])) for i in range(m)])

    def cost(x: np.ndarray) -> tuple[float, np.ndarray]:
        count[0] += 1
        c, g = _cost_and_gradient(at(x), Q)
        return (c / c0, g / c0) if np.isfinite(c) else (1e300, np.zeros_like(x))

    constraints = []
    for i in range(m):
        def fun(x: np.ndarray, i: int = i) -> float:
            return 1.0 - _cost_and_gradient(at(x), Qs[i], gradient=False)[0]

        def jac(x: np.ndarray, i: int = i) -> np.ndarray:
            return -_cost_and_gradient(at(x), Qs[i])[1]

        constraints.append({"type": "ineq", "fun": fun, "jac": jac})
    # A device's frequency within a factor 4 of its free optimum, its damping ratio in [1e-4, 3]:
    # keeps SLSQP's trial steps on finite springs.
    bounds = [(x0[k] - np.log(4.0), x0[k] + np.log(4.0)) if k % 2 == 0 else (np.log(1e-4), np.log(3.0))
              for k in range(2 * m)]
    res = minimize(cost, x0, jac=True, method="SLSQP", constraints=constraints, bounds=bounds,
                   options={"ftol": 1e-12, "maxiter": 500})
    best_system = at(res.x)
    if not np.all(stroke_rms(best_system, intensity) <= stroke_rms_m * (1.0 + 1e-6)):
        raise ConfigError(f"passive tuning: no tuning found keeping every RMS stroke at or below "
                          f"{stroke_rms_m:g} m ({res.message})")
    return PassiveOptimum(best_system, tuple(tuning_of(a) for a in best_system.atmds),
                          h2_cost(best_system, Q), free.start_cost, free.evaluations + count[0])
