"""PCA-ATMD gain design on the complete building-ATMD-filter model (Sec. 4.5, Appendix).

``u = G·V·z`` with ``V = [d_rv; C]`` (Eq. 11/13) and the static gain G found by
:mod:`pcatmd_control.design.output_feedback`; ``Ga``, ``ga`` are backed out with Eq. 15. Cost of
Sec. 4.5: ``Q = w·ks`` on the floor displacements (relative to the base), ``w·ms`` on the floor
velocities, zero on the ATMD slider and filter states; ``R`` on u; ``Z0 = Ed·Edᵀ`` (an outer
product, REFERENCE §4: the text's ``EᵀE`` is a typo).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pcatmd_control.config.robustness_config import RobustnessSpec
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.gain_margin import scaled_loop, stable_over
from pcatmd_control.design.output_feedback import (
    ConstrainedResult,
    ConstraintState,
    Margin,
    OutputFeedbackProblem,
    OutputFeedbackResult,
    OutputLimit,
    Scenario,
    find_feasible,
    infeasible_reason,
    optimise_constrained,
    optimise_output_feedback,
)
from pcatmd_control.design.robustness import ModelStack, check_models
from pcatmd_control.errors import PcatmdError, UnstableError
from pcatmd_control.law.command_delay import delay_scenarios
from pcatmd_control.model.complete_model import PAPER_GAINS, CompleteModel, PhaseGains
from pcatmd_control.model.state_space import StructureModel

#: Neutral start: a small trajectory gain with a unit amplitude ratio (N·s/m, s).
NEUTRAL_GAINS = PhaseGains(Ga=10.0, ga=1.0)


class DesignError(PcatmdError):
    """No gains can be reported: none meet the margins, or none are positive."""


@dataclass(frozen=True)
class PhaseDesign:
    """Designed phase-control gains and how they were found.

    Attributes:
        gains: designed ``(Ga, ga)`` (N·s/m, s), one per ATMD in ``all_gains``.
        G: the m×2m gain matrix of Eq. 13.
        cost_J: ``tr(H·Z0)`` at the designed gains.
        cost_J_paper_gains: J at the paper's gains (Ga = 420.7233, ga = 0.9026), same model;
            nan when the paper's gains are unstable on this specimen.
        spectral_radius: ``max|λ(A + BGV)|``.
        margin_active / margin_reason: whether a constraint (the stability margin, or with
            ``robust`` a robustness constraint) or J decided the gains, in one line.
        iterations, elapsed_s: optimiser effort (s), nominal and robust stages together.
        rel_grad: ``‖dJ/dG ⊙ G‖/J`` at the result (not 0 when a constraint is active).
        result: the nominal optimiser's result (history of iterates etc.).
        robust: True when the robustness constraints of ``design.robustness`` were imposed.
        nominal: the unconstrained (``--nominal``) design this one started from (None for a
            nominal design itself).
        constraints: every constraint at the result (robust designs).
        active: names of the constraints that decide the gains (robust designs).
        paper_gains_stable: whether the paper's gains give a stable loop here.
        all_gains: every ATMD's gains (``gains`` is the first).
        check_set: the error-set models the robust design was checked on.
    """

    gains: PhaseGains
    G: np.ndarray
    cost_J: float
    cost_J_paper_gains: float
    spectral_radius: float
    margin_active: bool
    margin_reason: str
    iterations: int
    elapsed_s: float
    rel_grad: float
    result: OutputFeedbackResult
    robust: bool = False
    nominal: PhaseDesign | None = None
    constraints: tuple[ConstraintState, ...] = ()
    active: tuple[str, ...] = ()
    paper_gains_stable: bool = True
    all_gains: tuple[PhaseGains, ...] = ()
    check_set: ModelStack | None = None

    @property
    def cost_of_robustness_pct(self) -> float:
        """J against the nominal optimum's, in % (0 for a nominal design)."""
        if self.nominal is None:
            return 0.0
        return 100.0 * (self.cost_J / self.nominal.cost_J - 1.0)


def structure_state_weight(specimen: Specimen, structure: StructureModel | None = None) -> np.ndarray:
    """Sec. 4.5's Q on the structure + ATMD states ``z_s`` (zeros on the slider)."""
    sm = structure or specimen.structure_model()
    b = specimen.system.building
    floors = range(b.n_floors, 0, -1)  # ks and ms are top floor first
    Px = np.vstack([sm.displacement_row(f) for f in floors])
    Pv = np.vstack([sm.velocity_row(f) for f in floors])
    w = specimen.design.structure_weight
    return w * (Px.T @ b.stiffness_matrix() @ Px + Pv.T @ b.mass_matrix() @ Pv)


def structure_weight_matrix(specimen: Specimen, model: CompleteModel | None = None) -> np.ndarray:
    """Q of Sec. 4.5 on the complete state (zeros on slider and filter states)."""
    model = model or specimen.complete_model()
    ns = model.structure.n_states
    Q = np.zeros((model.n_states, model.n_states))
    Q[:ns, :ns] = structure_state_weight(specimen, model.structure)
    return Q


def design_problem(specimen: Specimen, model: CompleteModel | None = None,
                   margin: Margin | None = None) -> OutputFeedbackProblem:
    """The output-feedback problem of Sec. 4.5 for ``specimen`` (margin from its config)."""
    model = model or specimen.complete_model()
    d = specimen.design
    margin = margin or Margin(d.max_spectral_radius, d.min_damping_ratio, specimen.dt)
    R = d.control_weight_R * np.eye(model.n_atmds)
    return OutputFeedbackProblem(
        model.A, model.B, model.output_matrix(), structure_weight_matrix(specimen, model), R,
        model.E @ model.E.T, free=_phase_mask(model.n_atmds), margin=margin,
        output_limits=response_limits(specimen, model),
    )


def response_limits(specimen: Specimen, model: CompleteModel | None = None) -> tuple[OutputLimit, ...]:
    """The RMS limits of ``design.response_limits`` per ATMD (stroke, commanded force, the motor's
    whole force, slider velocity): :func:`pcatmd_control.design.response_limits.output_limits`."""
    from pcatmd_control.design.response_limits import output_limits

    return output_limits(specimen, model)


def _phase_mask(m: int) -> np.ndarray:
    """Each ATMD's u sees only its own [v_rel; y_f] (block diagonal G)."""
    mask = np.zeros((m, 2 * m), dtype=bool)
    for i in range(m):
        mask[i, 2 * i : 2 * i + 2] = True
    return mask


def phase_cost(specimen: Specimen, gains: PhaseGains, model: CompleteModel | None = None) -> float:
    """J of Sec. 4.5 at ``gains`` (raises UnstableError when the loop is unstable)."""
    model = model or specimen.complete_model()
    problem = design_problem(specimen, model, margin=Margin())
    return problem.cost(model.phase_gain_matrix(gains))


def positive_lower_bounds(m: int) -> np.ndarray:
    """Lower bounds on G (m×2m) keeping every Ga and ga positive: G entries > 0 on each
    ATMD's own block (Eq. 13 with ``1 - Ga·ga·D > 0``), -inf elsewhere."""
    low = np.full((m, 2 * m), -np.inf)
    low[_phase_mask(m)] = 0.0
    return low


def _paper_stable(model: CompleteModel) -> bool:
    """Do the paper's gains give a Schur-stable loop on this model (one ATMD only)?"""
    if model.n_atmds != 1:
        return False
    try:
        return model.spectral_radius(model.closed_loop(PAPER_GAINS)) < 1.0
    except PcatmdError:
        return False


def design_phase_gains(
    specimen: Specimen,
    start: PhaseGains | None = None,
    margin: Margin | None = None,
    *,
    robust: bool = True,
    robustness: RobustnessSpec | None = None,
) -> PhaseDesign:
    """Design ``(Ga, ga)`` by direct output feedback from ``start`` (default: neutral gains).

    ``robust=True`` (the default): minimise J subject to the margins of ``robustness``
    (default: the specimen's ``design.robustness``): stability with each Ga scaled over
    [0, k_Ga] and each ga over [0, k_ga] (checked exactly, :mod:`pcatmd_control.design.gain_margin`),
    and for every model of the error set's check set (:mod:`pcatmd_control.design.robustness`), each
    with the spectral-radius limit of ``margin``. ``robust=False``: the unconstrained optimum
    inside ``margin`` only (``pcatmd design --nominal``).

    Runs on one BLAS thread (:func:`pcatmd_control.model.blas.one_blas_thread`): the loops have tens
    to a hundred states, where a second OpenBLAS thread beside other work multiplies the time
    (the 30-storey robust design: 3 s of CPU on one thread, over 80 s of wall on two at load
    10), and one thread makes the result the same whatever the machine's core count.

    Raises:
        DesignError: no gains meet the margins (the message names the one that cannot be met),
            or J is lowest with a gain at zero (no positive gains to report).
    """
    from pcatmd_control.model.blas import one_blas_thread

    with one_blas_thread():
        return _design_phase_gains(specimen, start, margin, robust, robustness)


def _design_phase_gains(specimen: Specimen, start: PhaseGains | None, margin: Margin | None,
                        robust: bool, robustness: RobustnessSpec | None) -> PhaseDesign:
    model = specimen.complete_model()
    problem = design_problem(specimen, model, margin)
    start = start or NEUTRAL_GAINS
    m = model.n_atmds
    low = positive_lower_bounds(m)
    paper_ok = _paper_stable(model)
    G_start = model.phase_gain_matrix((start,) * m)
    if not problem.within_margin(G_start):
        feasible, worst = find_feasible(problem, G_start, [], low)
        if feasible is None:
            raise DesignError(f"design: {infeasible_reason(worst)}")
        G_start = feasible
    res = optimise_output_feedback(problem, G_start, lower=low)
    G_nom, J_nom, reason_nom, rho_nom = res.G, res.J, res.margin_reason, res.spectral_radius
    active_nom, iters_nom, t_nom, rel_nom = res.margin_active, res.iterations, res.elapsed_s, res.rel_grad
    states_nom: tuple[ConstraintState, ...] = ()
    if problem.output_limits:
        # design.response_limits: the RMS strokes / forces are constraints of the nominal design too (they are
        # a requirement of the device, not a robustness margin), from the unconstrained optimum.
        lim = optimise_constrained(problem, res.G, [], lower=low)
        if not lim.feasible:
            raise DesignError(f"design: {lim.reason}")
        G_nom, J_nom, reason_nom, rel_nom = lim.G, lim.J, lim.reason, lim.rel_grad
        rho_nom = model.spectral_radius(model.A + model.B @ lim.G @ model.output_matrix())
        active_nom, iters_nom, t_nom = bool(lim.active), iters_nom + lim.iterations, t_nom + lim.elapsed_s
        states_nom = tuple(lim.constraints)
    _refuse_bound_solution(G_nom, low, reason_nom, specimen)
    J_paper = float("nan")
    if paper_ok:
        try:
            J_paper = problem.cost(model.phase_gain_matrix(PAPER_GAINS))
        except UnstableError:
            J_paper = float("nan")
    gains = model.gains_from_matrix(G_nom)
    nominal = PhaseDesign(
        gains=gains[0], G=G_nom, cost_J=J_nom, cost_J_paper_gains=J_paper,
        spectral_radius=rho_nom, margin_active=active_nom,
        margin_reason=reason_nom, iterations=iters_nom, elapsed_s=t_nom,
        rel_grad=rel_nom, result=res, paper_gains_stable=paper_ok, all_gains=gains,
        constraints=states_nom, active=tuple(c.name for c in states_nom if c.active),
    )
    if not robust:
        return nominal
    spec = robustness or specimen.design.robustness
    stack = check_models(specimen, spec)
    # With response limits the nominal design is itself a constrained optimum (above); without
    # them (the paper's specimen) the robust stage starts from the unconstrained optimum.
    rob = _robust_stage(model, problem, G_nom, spec, low, stack,
                        start_is_optimal=bool(problem.output_limits))
    if not rob.feasible:
        raise DesignError(f"design: {rob.reason}")
    _refuse_bound_solution(rob.G, low, rob.reason, specimen)
    gains = model.gains_from_matrix(rob.G)
    rho = model.spectral_radius(model.A + model.B @ rob.G @ model.output_matrix())
    return PhaseDesign(
        gains=gains[0], G=rob.G, cost_J=rob.J, cost_J_paper_gains=J_paper, spectral_radius=rho,
        margin_active=bool(rob.active), margin_reason=rob.reason,
        iterations=iters_nom + rob.iterations, elapsed_s=t_nom + rob.elapsed_s,
        rel_grad=rob.rel_grad, result=res, robust=True, nominal=nominal,
        constraints=tuple(rob.constraints), active=tuple(rob.active), paper_gains_stable=paper_ok,
        all_gains=gains, check_set=stack,
    )


def _refuse_bound_solution(G: np.ndarray, low: np.ndarray, reason: str, specimen: Specimen) -> None:
    free = np.isfinite(low)
    if np.any(G[free] <= 1e-3 * np.max(np.abs(G[free]))) or reason.startswith("bound decided"):
        from pcatmd_control.config.filter_config import filter_mismatch_note

        # A filter that does not pass the tuned mode is the likelier cause than the damping: name it.
        note = filter_mismatch_note(specimen)
        raise DesignError(
            "design: J is lowest with a gain at zero on this building (the search ran into Ga > 0, "
            "ga > 0): active control does not lower J here, so there are no positive gains to report "
            + ("(check the building's damping ratios and the ATMD's tuning)" if not note else
               f"({note.removeprefix('; ')})")
        )


def gain_scalings(m: int, spec: RobustnessSpec) -> list[tuple[str, np.ndarray, float, float]]:
    """The gain-scaling margins, loop at a time: (name, pattern on K, s_lo, s_hi) per ATMD.

    Ga scales ATMD i's whole row of K (``[Ga, Ga·ga]``) over [0, k_Ga]; ga its acceleration
    entry over [0, k_ga].
    """
    out = []
    for i in range(m):
        tag = "" if m == 1 else f"[{i + 1}]"
        pat_Ga = np.zeros((m, 2 * m), dtype=bool)
        pat_Ga[i, 2 * i : 2 * i + 2] = True
        pat_ga = np.zeros((m, 2 * m), dtype=bool)
        pat_ga[i, 2 * i + 1] = True
        out.append((f"Ga{tag}", pat_Ga, 0.0, spec.Ga_scale))
        out.append((f"ga{tag}", pat_ga, 0.0, spec.ga_scale))
    return out


def _scale_matrix(pattern: np.ndarray, s: float) -> np.ndarray:
    return np.where(pattern, s, 1.0)


def _robust_stage(model: CompleteModel, problem: OutputFeedbackProblem, G_nom: np.ndarray,
                  spec: RobustnessSpec, low: np.ndarray, stack: ModelStack,
                  start_is_optimal: bool = False) -> ConstrainedResult:
    """The constrained solve of :func:`design_phase_gains` (exchange over the check set).
    ``start_is_optimal``: G_nom is the optimum under the problem's own constraints, so it is the
    answer when it already keeps every robust margin (:func:`optimise_constrained`)."""
    scen, verify = robust_scenarios(model, problem, spec, stack)
    return optimise_constrained(problem, G_nom, scen + verify(G_nom, exact=False), verify=verify, lower=low,
                                start_is_optimal=start_is_optimal)


def robust_scenarios(model: CompleteModel, problem: OutputFeedbackProblem, spec: RobustnessSpec,
                     stack: ModelStack) -> tuple[list[Scenario], Callable[..., list[Scenario]]]:
    """The robustness margins as scenarios: each gain scaling's end points, the sampled loop with
    the command held d = 0..``spec.command_delay_samples`` extra samples
    (:func:`pcatmd_control.law.command_delay.delay_scenarios`), and ``verify(G, exact=True)`` returning
    the scenarios G violates (the exact scaling checks' first unstable scale, the three worst
    models of the check set over the limit) for an exchange method. The one-ATMD robust design and
    the decentralised design of N ATMDs both take their constraints from here."""
    A, B, V, F = model.A, model.B, model.output_matrix(), model.output_feedthrough()
    lim = min(problem.margin.max_spectral_radius, 1.0)
    scalings = gain_scalings(model.n_atmds, spec)
    scen = []
    for name, pat, lo, hi in scalings:
        scen.append(Scenario(f"{name} x {hi:g}", A, B, V, F, F, _scale_matrix(pat, hi), lim))
        if name.startswith("ga"):
            scen.append(Scenario(f"{name} x {lo:g}", A, B, V, F, F, _scale_matrix(pat, lo), lim))
    scen += delay_scenarios(model, spec.command_delay_samples, lim)
    ones = np.ones((model.n_atmds, 2 * model.n_atmds))

    def verify(G: np.ndarray, exact: bool = True) -> list[Scenario]:
        K = G @ np.linalg.inv(np.eye(G.shape[1]) + F @ G)
        new = []
        for name, pat, lo, hi in scalings if exact else ():
            ok, s_bad = stable_over(scaled_loop(A, B, V, F, K, pat), hi, lo)
            if not ok and s_bad is not None:
                new.append(Scenario(f"{name} x {s_bad:.6g}", A, B, V, F, F, _scale_matrix(pat, s_bad), lim))
        if len(stack):
            rho = stack.spectral_radii(K)
            for i in np.argsort(rho)[::-1][:3]:
                if rho[i] > lim:
                    Ai, Bi, Vi, Fi = stack.model(int(i))
                    name = f"model {stack.perturbations[i].describe()}"
                    new.append(Scenario(name, Ai, Bi, Vi, Fi, F, ones, lim))
        return new

    return scen, verify


def check_gains(specimen: Specimen, gains: PhaseGains, model: CompleteModel | None = None) -> None:
    """Refuse gains whose paper-model closed loop ``A + BGV`` is not Schur-stable.

    Raises:
        UnstableError: with the spectral radius and the gains in the message.
    """
    model = model or specimen.complete_model()
    rho = model.spectral_radius(model.closed_loop(gains))
    if not rho < 1.0:
        raise UnstableError(
            f"gains: Ga={gains.Ga:g}, ga={gains.ga:g} make the closed loop A+BGV unstable "
            f"(spectral radius {rho:.6f} >= 1)"
        )


def check_filter_in_loop(specimen: Specimen, gains: PhaseGains | None = None) -> None:
    """Refuse a filter that is stable on its own but destabilises the loop at ``gains``.

    (A filter that is itself unstable never gets here: :class:`IirFilter` refuses it.)

    Raises:
        UnstableError: message says the filter is stable but the loop with it is not.
    """
    gains = gains or specimen.gains or PAPER_GAINS
    model = specimen.complete_model()
    rho = model.spectral_radius(model.closed_loop(gains))
    if not rho < 1.0:
        raise UnstableError(
            f"filter: stable by itself, but with it the closed loop at Ga={gains.Ga:g}, "
            f"ga={gains.ga:g} is unstable (spectral radius {rho:.6f} >= 1)"
        )
