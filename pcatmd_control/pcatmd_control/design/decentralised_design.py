"""Decentralised design of m PCA-ATMDs at once (Sec. 4.5 with a block-diagonal G), and the
centralised full-state LQR they are measured against.

Each ATMD i runs Eq. 12 on its own signals only, ``u_i = Ga_i·(v_rel,i + ga_i·y_f,i)``: G of Eq. 13
is block diagonal (:func:`pcatmd_control.design.gain_design.design_problem` masks the rest). All 2m gains
minimise the one cost of Sec. 4.5, ``J = tr(H·Z0)`` (Eqs. A7-A11, the Lyapunov solutions and the
gradient of :class:`~pcatmd_control.design.output_feedback.OutputFeedbackProblem`), at once.

Why not the unconstrained optimiser of the one-ATMD design: on the 10-storey building with 2 or 3
ATMDs, J keeps falling as a Ga grows towards ``2·(md+mi)/Δt``, where the ATMD's own sampled velocity
loop ``v[k+1] ≈ (1 - Ga·Δt/(md+mi))·v[k]`` puts a pole at -1 (a force alternating sign every
sample), and ga goes negative on some ATMDs (no longer the phase-control law). Neither the
spectral-radius margin (that pole has |λ| just under 1) nor a damping-ratio margin stops it. So here:

* the gains are searched as ``log Ga_i``, ``log ga_i``: both stay positive (Eq. 12's law; Sec. 3's
  phase argument needs ga > 0), and a unit step means the same for every entry;
* each Ga_i is kept at or below ``γ·(md_i+mi_i)/Δt`` (the *velocity-loop guard*) with
  ``γ = 0.95·2/k_Ga`` and k_Ga the Ga gain-scaling margin of ``design.robustness``
  (default 2): Ga scaled by k_Ga then leaves that pole at ``1 - 0.95·2 = -0.9``, inside the unit
  circle (at γ = 1 the ×2-scaled loop loses stability at 1.987, measured); for the paper's specimen
  Ga/((md+mi)/Δt) = 0.41, for the one-ATMD design on the 10-storey building 0.04, so the guard
  never binds on a one-ATMD design;
* the specimen's margin (largest spectral radius, smallest damping ratio) is an inequality
  constraint, and SLSQP (few variables: 2m) finishes on whichever constraint decides.

Afterwards the result is checked against every margin of ``design.robustness``
(:func:`robustness_report`: Ga_i and ga_i scaled over [0, k] exactly, per ATMD,
:func:`pcatmd_control.design.gain_margin.stable_over`; the error set's check models,
:func:`pcatmd_control.design.robustness.check_models`); the report says which hold. They are checked, not
imposed: the one-ATMD robust design's constrained stage (``gain_design``) is not run on 2m gains.

Start: every ATMD at the same ga and a Ga proportional to its moving mass, first optimised as two
parameters from the best point of a coarse log grid (for one ATMD that *is* the paper's design, and
lands on the one-ATMD optimiser's gains), then all 2m entries freed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.gain_design import (
    DesignError,
    design_problem,
    robust_scenarios,
)
from pcatmd_control.design.output_feedback import (
    ConstraintState,
    Margin,
    OutputFeedbackProblem,
    Scenario,
    constraint_values,
    infeasible_reason,
    kind_of,
)
from pcatmd_control.design.robustness import ModelStack, check_models
from pcatmd_control.errors import ConfigError, PcatmdError, UnstableError
from pcatmd_control.law.command_delay import delayed_spectral_radii
from pcatmd_control.model.blas import one_blas_thread
from pcatmd_control.model.complete_model import CompleteModel, PhaseGains

#: Bounds of the search on ga (s): far outside any useful amplitude ratio, they only keep the
#: logarithm finite. A design that ends on one says so.
GA_RATIO_BOUNDS_S = (1e-4, 1e3)
#: Smallest Ga searched, as a fraction of the velocity-loop guard (md+mi)/Δt.
GA_MIN_FRACTION = 1e-7
#: Points per axis of the coarse (Ga, ga) grid the two-parameter stage starts from.
GRID_POINTS = 11
#: Fraction of the velocity-loop limit 2·(md+mi)/(k_Ga·Δt) the guard keeps (module docstring).
GUARD_FRACTION = 0.95


@dataclass(frozen=True)
class DecentralisedDesign:
    """Designed gains of m decentralised PCA-ATMDs.

    Attributes:
        gains: ``(Ga_i, ga_i)`` per ATMD, order of ``specimen.system.atmds`` (N·s/m, s).
        G: the m×2m block-diagonal gain matrix of Eq. 13.
        cost_J: J of Sec. 4.5 at the gains; cost_J_passive: J with u = 0 (the same ATMDs passive).
        spectral_radius, min_damping_ratio: of the paper-model loop ``A + B·G·V``.
        velocity_loop_fraction: ``Ga_i·Δt/(md_i+mi_i)`` per ATMD (the guard: 0.95·2/k_Ga).
        decided_by: one line: which constraint (or none: an interior minimum) decided.
        iterations, evaluations, elapsed_s: optimiser effort (s).
        robustness: :func:`robustness_report` of the result (JSON-ready).
    """

    gains: tuple[PhaseGains, ...]
    G: np.ndarray
    cost_J: float
    cost_J_passive: float
    spectral_radius: float
    min_damping_ratio: float
    velocity_loop_fraction: tuple[float, ...]
    decided_by: str
    iterations: int
    evaluations: int
    elapsed_s: float
    robustness: dict | None = None
    robust: bool = False
    nominal_gains: tuple[PhaseGains, ...] = ()
    cost_J_nominal: float = float("nan")
    nominal_decided_by: str = ""
    constraints: tuple[ConstraintState, ...] = ()
    active: tuple[str, ...] = ()
    response_rms: tuple[tuple[str, float, float], ...] = ()
    nominal_response_rms: tuple[tuple[str, float, float], ...] = ()
    #: the error set's check-set models the robust stage used (None for a nominal design).
    check_set: ModelStack | None = None

    @property
    def all_gains(self) -> tuple[PhaseGains, ...]:
        """Every ATMD's gains (as :attr:`pcatmd_control.design.gain_design.PhaseDesign.all_gains`)."""
        return self.gains

    @property
    def cost_of_robustness_pct(self) -> float:
        """J against the nominal (``--nominal``) optimum's, in % (0 for a nominal design)."""
        if not self.robust or not np.isfinite(self.cost_J_nominal):
            return 0.0
        return 100.0 * (self.cost_J / self.cost_J_nominal - 1.0)


class _LogProblem:
    """J and dJ/dθ for ``θ = [log Ga_1..m, log ga_1..m]`` on an output-feedback problem."""

    def __init__(self, model: CompleteModel, problem: OutputFeedbackProblem) -> None:
        self.model, self.problem = model, problem
        self.m = model.n_atmds
        self.F = model.output_feedthrough()
        self.J_ref = 1.0
        #: The margins of design.robustness as scenarios (robust stage): each loop's spectral
        #: radius under its limit.
        self.scenarios: list[Scenario] = []

    def gains(self, th: np.ndarray) -> tuple[PhaseGains, ...]:
        m = self.m
        return tuple(PhaseGains(Ga=float(np.exp(th[i])), ga=float(np.exp(th[m + i]))) for i in range(m))

    def G(self, th: np.ndarray) -> np.ndarray:
        return self.model.phase_gain_matrix(self.gains(th))

    def fun(self, th: np.ndarray) -> tuple[float, np.ndarray]:
        m = self.m
        K = self.model.local_gain_matrix(self.gains(th))
        try:
            S = np.linalg.inv(np.eye(m) - K @ self.F)
            G = S @ K
            ev = self.problem.evaluate(G)
        except (UnstableError, np.linalg.LinAlgError):
            # Outside the stable set: a large value (the margin constraint keeps SLSQP away).
            return 10.0, np.zeros_like(th)
        return ev.J / self.J_ref, self._theta_grad(K, S, G, ev.grad) / self.J_ref

    def _theta_grad(self, K: np.ndarray, S: np.ndarray, G: np.ndarray, dG: np.ndarray) -> np.ndarray:
        """d/dθ of a function of G from its dG (m×2m)."""
        m = self.m
        # G = (I - K F)⁻¹ K  =>  df/dK = Sᵀ (df/dG) (I + F G)ᵀ.
        dK = S.T @ dG @ (np.eye(2 * m) + self.F @ G).T
        g = np.empty(2 * m)
        for i in range(m):
            Ga, ga = K[i, 2 * i], K[i, 2 * i + 1] / K[i, 2 * i]
            g[i] = dK[i, 2 * i] * Ga + dK[i, 2 * i + 1] * Ga * ga
            g[m + i] = dK[i, 2 * i + 1] * Ga * ga
        return g

    def _directions(self, th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray],
                                                    list[np.ndarray]]:
        """K, S = (I - K F)⁻¹, G = S K and, per θ_k, dK/dθ_k and dG/dθ_k = S·dK·(I + F G)
        (``G = (I - K F)⁻¹ K``, Eq. 13 with the loop's feed-through)."""
        m = self.m
        K = self.model.local_gain_matrix(self.gains(th))
        S = np.linalg.inv(np.eye(m) - K @ self.F)
        G = S @ K
        right = np.eye(2 * m) + self.F @ G
        dKs = []
        for k in range(2 * m):
            i = k % m
            dK = np.zeros_like(K)
            if k < m:  # d/d log Ga_i scales ATMD i's whole row [Ga, Ga·ga]
                dK[i, 2 * i : 2 * i + 2] = K[i, 2 * i : 2 * i + 2]
            else:  # d/d log ga_i scales its acceleration entry Ga·ga
                dK[i, 2 * i + 1] = K[i, 2 * i + 1]
            dKs.append(dK)
        return K, S, G, dKs, [S @ dK @ right for dK in dKs]

    def margin_jac(self, th: np.ndarray) -> np.ndarray:
        """d(margin)/dθ, analytically on the closed loop's one factorisation: the nominal spectral
        radius and damping ratio by first-order eigenvalue perturbation
        (:meth:`OutputFeedbackProblem.margin_derivatives`), each scenario's spectral radius the same
        way on its own loop (:func:`_scenario_radius_derivative`), the response-limit rows from
        :meth:`OutputFeedbackProblem.output_rms_grad`. Rows whose eigenvectors are unusable (a
        defective loop) fall back to forward differences of the eigenvalues."""
        c0, G_ok = self._margin_rows(th)
        n_lim = len(self.problem.output_limits)
        n_mg = c0.size
        mg = self.problem.margin
        n_nom = 2 if mg.min_damping_ratio > 0 else 1
        jac = np.zeros((n_mg + n_lim, th.size))
        fd = np.ones(n_mg, dtype=bool)  # rows still to difference
        dirs = None
        if G_ok is not None:
            try:
                K, S, G, dKs, dGs = self._directions(th)
                dirs = (K, S, G, dKs, dGs)
            except np.linalg.LinAlgError:
                dirs = None
        if dirs is not None:
            K, S, G, dKs, dGs = dirs
            nominal = self.problem.margin_derivatives(G, dGs)
            if nominal is not None:
                jac[0] = -nominal[0] / max(1.0 - mg.max_spectral_radius, 1e-6)
                if n_nom == 2:
                    jac[1] = nominal[1] / mg.min_damping_ratio
                fd[:n_nom] = False
            for r, sc in enumerate(self.scenarios):
                d = _scenario_radius_derivative(sc, K, dKs)
                if d is not None:
                    jac[n_nom + r] = -d / max(1.0 - sc.max_spectral_radius, 1e-6)
                    fd[n_nom + r] = False
        if np.any(fd):
            h = 1e-7
            for k in range(th.size):
                tk = th.copy()
                tk[k] += h
                jac[:n_mg, k][fd] = ((self._margin_rows(tk)[0] - c0) / h)[fd]
        if n_lim and dirs is not None:
            K, S, G, _dKs, _dGs = dirs
            try:
                _rms, grads = self.problem.output_rms_grad(G)
            except (np.linalg.LinAlgError, PcatmdError):
                return jac
            for r, (o, g) in enumerate(zip(self.problem.output_limits, grads, strict=True)):
                jac[n_mg + r] = -self._theta_grad(K, S, G, g) / o.limit
        return jac

    def _margin_rows(self, th: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The stability-margin rows of :meth:`margin`, and G (None where it cannot be formed)."""
        mg = self.problem.margin
        n = (2 if mg.min_damping_ratio > 0 else 1) + len(self.scenarios)
        try:
            G = self.G(th)
            if self.problem.output_limits:
                # The limits' rows need this loop's factorisation: its eigenvalues serve the
                # margin too (no second eigenvalue computation of the same loop).
                self.problem.schur_loop(G)
            rho, zeta = self.problem.margin_values(G)
        except (np.linalg.LinAlgError, PcatmdError, ValueError):
            return np.full(n, -1.0), None
        out = [(mg.max_spectral_radius - rho) / max(1.0 - mg.max_spectral_radius, 1e-6)]
        if mg.min_damping_ratio > 0:
            out.append((zeta - mg.min_damping_ratio) / mg.min_damping_ratio)
        for sc in self.scenarios:
            try:
                out.append(sc.slack(G))
            except (np.linalg.LinAlgError, PcatmdError, ValueError):
                out.append(-1.0)
        return np.asarray(out), (G if rho < 1.0 else None)

    def margin(self, th: np.ndarray) -> np.ndarray:
        """≥ 0 inside the margin (scaled to O(1) at its width), then inside each response limit
        of ``design.response_limits`` (each ATMD's RMS stroke / force, relative to its limit)."""
        out, G = self._margin_rows(th)
        n_lim = len(self.problem.output_limits)
        if not n_lim:
            return out
        lim = self.problem.output_slacks(G) if G is not None else np.full(n_lim, -1.0)
        return np.concatenate([out, lim])


def _scenario_radius_derivative(sc: Scenario, K: np.ndarray, dKs: list[np.ndarray]) -> np.ndarray | None:
    """d(spectral radius) of a scenario's loop along each dK of the local gains K (one per θ_k):
    its gains ``Ks = S ⊙ K``, ``G' = (I - Ks F)⁻¹ Ks``, ``dG' = (I - Ks F)⁻¹ (S ⊙ dK)(I + F G')``,
    then ``d|λ| = Re(conj(λ)·y·B·dG'·V·x)/|λ|`` for its eigenvalue of largest modulus (one eigen-
    decomposition instead of one per direction). None when its eigenvectors are too
    ill-conditioned (cond > 1e8) or its algebraic loop is singular."""
    try:
        Ks = sc.scale * K
        Ss = np.linalg.inv(np.eye(Ks.shape[0]) - Ks @ sc.F)
        Gs = Ss @ Ks
        lam, X = np.linalg.eig(sc.A + sc.B @ Gs @ sc.V)
        if not np.all(np.isfinite(lam)) or np.linalg.cond(X) > 1e8:
            return None
        i = int(np.argmax(np.abs(lam)))
        y = np.linalg.solve(X.T, np.eye(X.shape[0])[i])  # row i of X⁻¹: the left eigenvector
    except np.linalg.LinAlgError:
        return None
    yB, Vx = y @ sc.B, sc.V @ X[:, i]
    right = np.eye(Gs.shape[1]) + sc.F @ Gs
    dl = np.array([yB @ (Ss @ (sc.scale * dK) @ right) @ Vx for dK in dKs])
    return np.real(np.conj(lam[i]) * dl) / max(abs(lam[i]), 1e-300)


def velocity_loop_guards(specimen: Specimen) -> np.ndarray:
    """``γ·(md_i + mi_i)/Δt`` per ATMD (N·s/m, module docstring): the largest Ga_i the design allows."""
    gamma = GUARD_FRACTION * 2.0 / specimen.design.robustness.Ga_scale
    return np.array([gamma * a.moving_mass / specimen.dt for a in specimen.system.atmds])


def robustness_report(specimen: Specimen, gains: tuple[PhaseGains, ...],
                      stack: ModelStack | None = None) -> dict:
    """Which margins of ``design.robustness`` the gains keep: per ATMD, Ga_i scaled over
    [0, k_Ga] and ga_i over [0, k_ga] (exact, on the nominal model), the spectral radius of
    every model of the error set's check set (``stack``, if already built) and of the sampled
    loop with the command held d = 0..``command_delay_samples`` extra samples against the
    specimen's limit."""
    from pcatmd_control.design.gain_design import gain_scalings
    from pcatmd_control.design.gain_margin import scaled_loop, stable_over

    spec = specimen.design.robustness
    model = specimen.complete_model()
    A, B, V, F = model.A, model.B, model.output_matrix(), model.output_feedthrough()
    K = model.local_gain_matrix(gains)
    scalings = []
    for name, pattern, lo, hi in gain_scalings(model.n_atmds, spec):
        ok, bad = stable_over(scaled_loop(A, B, V, F, K, pattern), hi, lo)
        scalings.append({"name": name, "scaled_over": [lo, hi], "stable": bool(ok),
                         "first_unstable_scale": None if bad is None else float(bad)})
    stack = check_models(specimen, spec) if stack is None else stack
    rho = stack.spectral_radii(K) if len(stack) else np.zeros(0)
    lim = specimen.design.max_spectral_radius
    worst = float(np.max(rho)) if rho.size else float("nan")
    check = {"models": len(stack), "worst_spectral_radius": worst if rho.size else None,
             "limit": lim, "within_limit": bool(rho.size == 0 or worst <= lim),
             "worst_model": stack.perturbations[int(np.argmax(rho))].describe() if rho.size else None}
    D = spec.command_delay_samples
    radii = delayed_spectral_radii(model, gains, D)
    delay = {"samples_required": D, "spectral_radius_by_delay": [float(r) for r in radii], "limit": lim,
             "within_limit": bool(max(radii) <= lim)}
    held = all(x["stable"] for x in scalings) and check["within_limit"] and delay["within_limit"]
    return {"all_held": held, "gain_scaling": scalings, "check_set": check, "command_delay": delay}


def design_decentralised_gains(specimen: Specimen, margin: Margin | None = None,
                               max_iter: int = 200, robustness: bool = True, *,
                               robust: bool = True) -> DecentralisedDesign:
    """All m ATMDs' ``(Ga_i, ga_i)`` at once (module docstring), inside ``margin`` (default: the
    specimen's ``design`` margin) and ``design.response_limits``; with ``robust`` (the default)
    then subject to every margin of ``design.robustness`` as constraints (``--nominal``:
    ``robust=False``); then :func:`robustness_report` (``robustness=True``). Runs on one BLAS
    thread (:func:`pcatmd_control.model.blas.one_blas_thread`).

    Raises:
        UnstableError: the passive structure (G = 0) is already outside the margin.
        PcatmdError: the search ends outside the margin; DesignError: no gains meet the margins.
    """
    with one_blas_thread():
        return _design(specimen, margin, max_iter, robustness, robust)


def _rms_list(problem: OutputFeedbackProblem, G: np.ndarray) -> tuple[tuple[str, float, float], ...]:
    """(name, RMS, limit) of every limit of ``design.response_limits`` at G."""
    return tuple((o.name, float(r), o.limit) for o, r in zip(problem.output_limits, problem.output_rms(G),
                                                            strict=True))


def _design(specimen: Specimen, margin: Margin | None, max_iter: int,
            robustness: bool, robust: bool) -> DecentralisedDesign:
    t0 = time.perf_counter()
    model = specimen.complete_model()
    problem = design_problem(specimen, model, margin)
    lp = _LogProblem(model, problem)
    m = model.n_atmds
    G0 = np.zeros((m, 2 * m))
    if not problem.within_margin(G0):
        rho, zeta = problem.margin_values(G0)
        raise UnstableError(f"design: the passive structure is outside the stability margin (spectral "
                            f"radius {rho:.6f}, damping ratio {zeta:.4g})")
    J_passive = problem.cost(G0)
    lp.J_ref = J_passive
    guard = np.log(velocity_loop_guards(specimen))
    ga_lo, ga_hi = np.log(GA_RATIO_BOUNDS_S)
    ga_lo_G = guard + np.log(GA_MIN_FRACTION)
    bounds = [(float(lo), float(hi)) for lo, hi in zip(ga_lo_G, guard, strict=True)] + [(ga_lo, ga_hi)] * m
    cons = [{"type": "ineq", "fun": lp.margin, "jac": lp.margin_jac}]
    # Stage 1, two parameters: ga common, Ga_i = γ·(md_i+mi_i)/Δt (Ga in proportion to the mass).
    share = guard - guard.max()

    def expand(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[0] + share, np.full(m, x[1])])

    def fun2(x: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = lp.fun(expand(x))
        return f, np.array([g[:m].sum(), g[m:].sum()])

    b2 = [(float(ga_lo_G.max()), float(guard.min() - share.min())), (ga_lo, ga_hi)]
    # J has more than one local minimum in (Ga, ga) (one near the guard): start from the best
    # point of a coarse log grid (Ga 1e-5..1 of the guard, ga 0.01..100 s), deterministic.
    grid = [(b2[0][1] + a, g) for a in np.log(np.logspace(-5, 0, GRID_POINTS))
            for g in np.log(np.logspace(-2, 2, GRID_POINTS))]
    scores = []
    for x in grid:
        xa = np.array(x)
        scores.append(fun2(xa)[0] if np.all(lp.margin(expand(xa)) >= 0) else np.inf)
    x0 = np.array(grid[int(np.argmin(scores))])
    def jac2(x: np.ndarray) -> np.ndarray:
        jm = lp.margin_jac(expand(x))
        return np.column_stack([jm[:, :m].sum(axis=1), jm[:, m:].sum(axis=1)])

    r1 = minimize(fun2, x0, jac=True, method="SLSQP", bounds=b2,
                  constraints=[{"type": "ineq", "fun": lambda x: lp.margin(expand(x)), "jac": jac2}],
                  options={"maxiter": max_iter, "ftol": 1e-13})
    th = expand(r1.x)
    iterations = int(r1.nit)
    if m > 1:
        r2 = minimize(lp.fun, th, jac=True, method="SLSQP", bounds=bounds, constraints=cons,
                      options={"maxiter": max_iter, "ftol": 1e-13})
        if np.all(lp.margin(r2.x) >= -1e-6) and lp.fun(r2.x)[0] <= lp.fun(th)[0]:
            th = r2.x
        iterations += int(r2.nit)
    if not np.all(lp.margin(th) >= -1e-6):
        raise PcatmdError("design: the decentralised search ended outside the stability margin "
                          "or the response limits")
    nominal_gains = lp.gains(th)
    G = lp.G(th)
    decided = nominal_decided = _decided_by(specimen, lp, th, bounds, problem)
    J_nominal = problem.cost(G)
    nominal_rms = _rms_list(problem, G)
    constraints: tuple[ConstraintState, ...] = ()
    active: tuple[str, ...] = ()
    gains = nominal_gains
    stack = None
    if robust:
        # The margins of design.robustness imposed, as in the one-ATMD robust design and with its scenarios
        # (gain_design.robust_scenarios: Ga_i scaled over [0, k_Ga] and ga_i over [0, k_ga] per
        # ATMD, every model of the error set, by exchange), solved in the same log space as the
        # nominal search (in G the solve drove a Ga to ~0 on the tall building), with the stability
        # margin, the guards and the response limits kept.
        spec = specimen.design.robustness
        stack = check_models(specimen, spec)
        scen, verify = robust_scenarios(model, problem, spec, stack)
        lp.scenarios = scen + verify(G, exact=False)
        # The nominal point is J's optimum under the margin and the limits unless a search bound
        # holds it: when it also keeps every robust margin it is the robust optimum too.
        on_bound = any(x <= lo + 1e-6 or x >= hi - 1e-6 for x, (lo, hi) in zip(th, bounds, strict=True))
        done = not on_bound and np.all(lp.margin(th) >= -1e-6) and not verify(G)
        rounds = 0
        while not done:
            rounds += 1
            r = minimize(lp.fun, th, jac=True, method="SLSQP", bounds=bounds,
                         constraints=[{"type": "ineq", "fun": lp.margin, "jac": lp.margin_jac}],
                         options={"maxiter": max_iter, "ftol": 1e-13})
            iterations += int(r.nit)
            if not np.all(lp.margin(r.x) >= -1e-6):
                worst = min(constraint_values(problem, lp.G(r.x), lp.scenarios, None), key=lambda c: c[1])
                raise DesignError(f"design: {infeasible_reason(worst)}")
            th = r.x
            names = {sc.name for sc in lp.scenarios}
            new = [sc for sc in verify(lp.G(th)) if sc.name not in names]
            if not new or rounds >= 8:
                break
            lp.scenarios += new
        G = lp.G(th)
        gains = lp.gains(th)
        constraints = tuple(ConstraintState(n, v, lv, bool(sl < 1e-3))
                            for n, sl, v, lv in constraint_values(problem, G, lp.scenarios, None))
        active = tuple(c.name for c in constraints if c.active)
        if active:
            decided = "constraint decided: " + "; ".join(
                f"{c.name}: {kind_of(c.name)} {c.value:.6g} at its limit {c.limit:g}"
                for c in constraints if c.active)
        else:
            decided = "J decided: interior minimum inside every margin and limit"
        bound_text = _decided_by(specimen, lp, th, bounds, problem)
        if "ATMD on" in bound_text:
            parts = bound_text.split(": ", 1)[1].split("; ")
            decided += "; " + "; ".join(p for p in parts if p.startswith("ATMD on"))
    ev = problem.evaluate(G)
    frac = tuple(float(g.Ga) * specimen.dt / a.moving_mass
                 for g, a in zip(gains, specimen.system.atmds, strict=True))
    return DecentralisedDesign(
        gains=gains, G=G, cost_J=ev.J, cost_J_passive=J_passive, spectral_radius=ev.spectral_radius,
        min_damping_ratio=ev.min_damping_ratio, velocity_loop_fraction=frac,
        decided_by=decided, iterations=iterations,
        evaluations=problem.n_evaluations, elapsed_s=time.perf_counter() - t0,
        robustness=robustness_report(specimen, gains, stack) if robustness else None,
        check_set=stack,
        robust=robust, nominal_gains=nominal_gains, cost_J_nominal=J_nominal,
        nominal_decided_by=nominal_decided, constraints=constraints,
        active=active, response_rms=_rms_list(problem, G), nominal_response_rms=nominal_rms,
    )


def _decided_by(specimen: Specimen, lp: _LogProblem, th: np.ndarray, bounds: list[tuple[float, float]],
                problem: OutputFeedbackProblem) -> str:
    names = [f"floor {a.floor}" for a in specimen.system.atmds]
    m = lp.m
    which = []
    for i, (x, (lo, hi)) in enumerate(zip(th, bounds, strict=True)):
        j = i % m
        if i < m and x >= hi - 1e-6:
            which.append(f"ATMD on {names[j]}: Ga at its velocity-loop guard")
        elif i < m and x <= lo + 1e-6:
            which.append(f"ATMD on {names[j]}: Ga at its lower search bound (switched off: J is "
                         "lower with it passive)")
        elif i >= m and (x <= lo + 1e-6 or x >= hi - 1e-6):
            which.append(f"ATMD on {names[j]}: ga at a search bound {np.exp(x):.3g} s")
    mg = problem.margin
    c = lp.margin(th)
    if c[0] < 1e-3:
        which.append(f"spectral radius at its limit {mg.max_spectral_radius}")
    if len(c) > 1 and c[1] < 1e-3:
        which.append(f"damping ratio at its limit {mg.min_damping_ratio}")
    if not which:
        return "J decided: interior minimum inside the margin and the velocity-loop guards"
    return "constraint decided: " + "; ".join(which)


def centralised_lqr(specimen: Specimen, gains: tuple[PhaseGains, ...]):  # -> lqr.LqrDesign
    """Full-state LQR driving every ATMD (``u = -K z_s``, K m×n_s: each force sees every state),
    H2-matched as in the paper (Sec. 4.6): the H2 norm from ground to roof absolute acceleration
    equals the decentralised PCA-ATMDs' at ``gains`` (:func:`pcatmd_control.design.lqr.matched_lqr`)."""
    from pcatmd_control.design.lqr import matched_lqr

    if len(gains) != specimen.system.n_atmds:
        raise ConfigError(f"gains: expected one (Ga, ga) per ATMD ({specimen.system.n_atmds}), "
                          f"got {len(gains)}")
    with one_blas_thread():
        return matched_lqr(specimen, tuple(gains))  # type: ignore[arg-type]
