"""PCA-ATMD gain design on the complete building-ATMD-filter model (Sec. 4.5, Appendix).

``u = G·V·z`` with ``V = [d_rv; C]`` (Eq. 11/13) and the static gain G found by
:mod:`pcatmd_control.output_feedback`; ``Ga``, ``ga`` are backed out with Eq. 15. Cost of
Sec. 4.5: ``Q = w·ks`` on the floor displacements (relative to the base), ``w·ms`` on the floor
velocities, zero on the ATMD slider and filter states; ``R`` on u; ``Z0 = Ed·Edᵀ`` (an outer
product, REFERENCE §4: the text's ``EᵀE`` is a typo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .complete_model import PAPER_GAINS, CompleteModel, PhaseGains
from .errors import UnstableError
from .output_feedback import Margin, OutputFeedbackProblem, OutputFeedbackResult, optimise_output_feedback
from .specimen import Specimen
from .state_space import StructureModel

#: Neutral start: a small trajectory gain with a unit amplitude ratio (N·s/m, s).
NEUTRAL_GAINS = PhaseGains(Ga=10.0, ga=1.0)


@dataclass(frozen=True)
class PhaseDesign:
    """Designed phase-control gains and how they were found.

    Attributes:
        gains: designed ``(Ga, ga)`` (N·s/m, s).
        G: the 1×2 gain matrix of Eq. 13.
        cost_J: ``tr(H·Z0)`` at the designed gains.
        cost_J_paper_gains: J at the paper's gains (Ga = 420.7233, ga = 0.9026), same model.
        spectral_radius: ``max|λ(A + BGV)|``.
        margin_active / margin_reason: whether the stability margin or J decided the gains.
        iterations, elapsed_s: optimiser effort (s).
        rel_grad: ``‖dJ/dG ⊙ G‖/J`` at the result.
        result: the raw optimiser result (history of iterates etc.).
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
    )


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


def design_phase_gains(
    specimen: Specimen,
    start: PhaseGains | None = None,
    margin: Margin | None = None,
) -> PhaseDesign:
    """Design ``(Ga, ga)`` by direct output feedback from ``start`` (default: neutral gains)."""
    model = specimen.complete_model()
    problem = design_problem(specimen, model, margin)
    start = start or NEUTRAL_GAINS
    res = optimise_output_feedback(problem, model.phase_gain_matrix(start))
    (gains,) = model.gains_from_matrix(res.G)
    try:
        J_paper = problem.cost(model.phase_gain_matrix(PAPER_GAINS))
    except UnstableError:
        J_paper = float("nan")
    return PhaseDesign(
        gains=gains, G=res.G, cost_J=res.J, cost_J_paper_gains=J_paper,
        spectral_radius=res.spectral_radius, margin_active=res.margin_active,
        margin_reason=res.margin_reason, iterations=res.iterations, elapsed_s=res.elapsed_s,
        rel_grad=res.rel_grad, result=res,
    )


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
