"""The one gain-design entry point: every ATMD's ``(Ga, ga)`` of Eq. 12 for any specimen, one ATMD
being N = 1.

:func:`design_gains` minimises J of Sec. 4.5 (``tr(H·Z0)``, Eqs. A7-A11) inside the specimen's
stability margin and, robust by default, subject to the margins of ``design.robustness``. The
strategy follows from the specimen, not from the caller:

* one ATMD: direct output feedback on ``(Ga, ga)`` (the Appendix's gradient search, then the
  constrained robust stage): :func:`pcatmd_control.design.gain_design.design_phase_gains`;
* several: all 2m gains at once in ``log Ga_i``, ``log ga_i`` with a block-diagonal G and the
  velocity-loop guards: :func:`pcatmd_control.design.decentralised_design.design_decentralised_gains`
  (its module docstring says why the one-ATMD search does not carry over).

Both answer with one typed :class:`GainDesign` (per-ATMD tuples; the strategy's own record in
``detail`` for what only it knows, such as the one-ATMD optimiser's history), so every reader -- the
``design`` command, the design cache, ``simulate`` / ``experiment`` -- has one path for any N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.decentralised_design import DecentralisedDesign, design_decentralised_gains
from pcatmd_control.design.gain_design import PhaseDesign, design_phase_gains, design_problem
from pcatmd_control.design.output_feedback import ConstraintState, Margin
from pcatmd_control.design.robustness import ModelStack
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PhaseGains

Strategy = Literal["phase", "decentralised"]
#: One line per strategy, as the design report and ``design --json`` (``structure``) name it.
STRATEGY_TEXT: dict[str, str] = {
    "phase": "direct output feedback on (Ga, ga) (Appendix, Eqs. A7-A12)",
    "decentralised": "decentralised (block-diagonal G: u_i sees only its own floor and stroke)",
}
#: (name, RMS, limit) of each limit of ``design.response_limits`` (m, m/s or N).
RmsRows = tuple[tuple[str, float, float], ...]


@dataclass(frozen=True)
class GainDesign:
    """Designed gains of every ATMD of a specimen, whichever strategy found them.

    Attributes:
        strategy: ``"phase"`` (one ATMD) or ``"decentralised"`` (several), module docstring.
        gains: ``(Ga_i, ga_i)`` per ATMD (N·s/m, s), order of ``specimen.system.atmds``.
        G: the m×2m gain matrix of Eq. 13.
        cost_J: J of Sec. 4.5 at ``gains``; cost_J_passive: J with u = 0 (nan when the passive
            loop is outside the stable set).
        spectral_radius, min_damping_ratio: of the paper-model loop ``A + B·G·V``.
        velocity_loop_fraction: ``Ga_i·Δt/(md_i + mi_i)`` per ATMD (the sampled velocity loop).
        robust: True when the margins of ``design.robustness`` were imposed.
        decided_by: one line: which constraint (or J, an interior minimum) decided the gains.
        margin_active: True when a constraint, not a vanishing gradient, decided.
        constraints, active: every constraint at the result and the names of the active ones.
        nominal_gains, cost_J_nominal, nominal_decided_by: the ``--nominal`` optimum the robust
            design started from (the design itself when ``robust`` is False).
        response_rms, nominal_response_rms: (name, RMS, limit) per limit of
            ``design.response_limits`` at the designed and at the nominal gains.
        iterations, evaluations, elapsed_s: optimiser effort (s); ``evaluations`` 0 where the
            strategy does not count them.
        check_set: the error-set models the robust stage used (None for a nominal design).
        paper_gains_stable, cost_J_paper_gains: whether the paper's gains (one ATMD only) give a
            stable loop here, and J at them (nan otherwise).
        relative_gradient: ``‖dJ/dG ⊙ G‖/J`` at the result (the one-ATMD search; None otherwise).
        detail: the strategy's own record (:class:`PhaseDesign` or :class:`DecentralisedDesign`).
    """

    strategy: Strategy
    gains: tuple[PhaseGains, ...]
    G: np.ndarray
    cost_J: float
    cost_J_passive: float
    spectral_radius: float
    min_damping_ratio: float
    velocity_loop_fraction: tuple[float, ...]
    robust: bool
    decided_by: str
    margin_active: bool
    constraints: tuple[ConstraintState, ...]
    active: tuple[str, ...]
    nominal_gains: tuple[PhaseGains, ...]
    cost_J_nominal: float
    nominal_decided_by: str
    response_rms: RmsRows
    nominal_response_rms: RmsRows
    iterations: int
    evaluations: int
    elapsed_s: float
    check_set: ModelStack | None
    paper_gains_stable: bool
    cost_J_paper_gains: float
    relative_gradient: float | None
    detail: PhaseDesign | DecentralisedDesign

    @property
    def all_gains(self) -> tuple[PhaseGains, ...]:
        """Every ATMD's gains (the same tuple as :attr:`gains`)."""
        return self.gains

    @property
    def n_atmds(self) -> int:
        return len(self.gains)

    @property
    def cost_of_robustness_pct(self) -> float:
        """J against the nominal (``--nominal``) optimum's, in % (0 for a nominal design)."""
        if not self.robust or not math.isfinite(self.cost_J_nominal):
            return 0.0
        return 100.0 * (self.cost_J / self.cost_J_nominal - 1.0)


def design_gains(specimen: Specimen, start: PhaseGains | None = None, margin: Margin | None = None, *,
                 robust: bool = True) -> GainDesign:
    """The gains of Eq. 12 for every ATMD of ``specimen`` minimising J of Sec. 4.5 (Eq. A11) inside
    ``margin`` (default: the specimen's ``design`` margin) and, with ``robust`` (the default;
    ``--nominal``: False), subject to the margins of ``design.robustness``. The strategy is chosen
    here from the number of ATMDs (module docstring); ``start`` is the one-ATMD search's starting
    point (N·s/m, s; default the neutral gains), the decentralised search starts from its own grid.
    Runs on one BLAS thread, as both strategies do.

    Raises:
        DesignError: no gains meet the margins, or J is lowest with a gain at zero;
        UnstableError: the passive structure is already outside the margin (several ATMDs);
        PcatmdError: the search ends outside it.
    """
    if specimen.n_atmds == 1:
        return _from_phase(specimen, design_phase_gains(specimen, start, margin, robust=robust), margin)
    return _from_decentralised(specimen, design_decentralised_gains(specimen, margin, robust=robust))


def _velocity_fractions(specimen: Specimen, gains: tuple[PhaseGains, ...]) -> tuple[float, ...]:
    return tuple(float(g.Ga) * specimen.dt / a.moving_mass
                 for g, a in zip(gains, specimen.system.atmds, strict=True))


def _from_phase(specimen: Specimen, d: PhaseDesign, margin: Margin | None) -> GainDesign:
    """The one-ATMD record as a :class:`GainDesign` (the passive J, the damping ratio and the RMS
    rows evaluated on the design's own problem: the gains and J are the search's, untouched)."""
    model = specimen.complete_model()
    problem = design_problem(specimen, model, margin)
    try:
        J_passive = problem.cost(np.zeros_like(d.G))
    except PcatmdError:
        J_passive = float("nan")
    _rho, zeta = problem.margin_values(d.G)
    nominal = d.nominal or d

    def rms(G: np.ndarray) -> RmsRows:
        return tuple((o.name, float(r), o.limit)
                     for o, r in zip(problem.output_limits, problem.output_rms(G), strict=True))

    gains = tuple(d.all_gains) or (d.gains,)
    nominal_gains = tuple(nominal.all_gains) or (nominal.gains,)
    return GainDesign(
        strategy="phase", gains=gains, G=d.G, cost_J=d.cost_J, cost_J_passive=J_passive,
        spectral_radius=d.spectral_radius, min_damping_ratio=float(zeta),
        velocity_loop_fraction=_velocity_fractions(specimen, gains), robust=d.robust,
        decided_by=d.margin_reason, margin_active=d.margin_active, constraints=d.constraints,
        active=d.active, nominal_gains=nominal_gains, cost_J_nominal=nominal.cost_J,
        nominal_decided_by=nominal.margin_reason,
        response_rms=rms(d.G) if problem.output_limits else (),
        nominal_response_rms=rms(nominal.G) if problem.output_limits else (),
        iterations=d.iterations, evaluations=0, elapsed_s=d.elapsed_s,
        check_set=d.check_set, paper_gains_stable=d.paper_gains_stable,
        cost_J_paper_gains=d.cost_J_paper_gains, relative_gradient=d.rel_grad, detail=d,
    )


def _from_decentralised(specimen: Specimen, d: DecentralisedDesign) -> GainDesign:
    return GainDesign(
        strategy="decentralised", gains=tuple(d.gains), G=d.G, cost_J=d.cost_J,
        cost_J_passive=d.cost_J_passive, spectral_radius=d.spectral_radius,
        min_damping_ratio=d.min_damping_ratio, velocity_loop_fraction=d.velocity_loop_fraction,
        robust=d.robust, decided_by=d.decided_by, margin_active=bool(d.active) or d.decided_by.startswith(
            "constraint"), constraints=d.constraints, active=d.active,
        nominal_gains=tuple(d.nominal_gains) or tuple(d.gains),
        cost_J_nominal=d.cost_J_nominal if math.isfinite(d.cost_J_nominal) else d.cost_J,
        nominal_decided_by=d.nominal_decided_by or d.decided_by, response_rms=d.response_rms,
        nominal_response_rms=d.nominal_response_rms, iterations=d.iterations,
        evaluations=d.evaluations, elapsed_s=d.elapsed_s, check_set=d.check_set,
        paper_gains_stable=False, cost_J_paper_gains=float("nan"), relative_gradient=None, detail=d,
    )
