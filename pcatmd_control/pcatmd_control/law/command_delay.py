"""The sampled closed loop with the command held for d extra samples, and the delay margin.

What the nodes run (:meth:`CompleteModel.sampled_closed_loop`): the sample at ``t_k`` sees the
force still held from the previous step, the controller answers it with ``u[k] = K·y[k]``, and the
plant holds ``u[k]`` over ``[t_k, t_k+1)``. In real time a command that misses its deadline is not
applied: the plant holds the latest command it has (``plant_node`` ``_realtime_tick``; a command
older than one period is dropped), so a controller that is d samples late puts the force
``w[k] = u[k-d]`` on the structure. This module is that loop, linear and time-invariant, for a
constant d (a d-sample transport delay of the command; sporadic misses are a time-varying mix
of d = 0 and d >= 1, and a loop stable with margin for every d up to D is the design target).

State ``x = [z; q_1; ...; q_{d+1}]`` with ``q_j = u[k-j]`` (one value per ATMD each)::

    y[k]    = V z[k] + F q_{d+1}[k]              # accelerometer sees the force of the last step
    u[k]    = K y[k]                             # Eq. 12 per ATMD, no algebraic loop
    z[k+1]  = A z + B_s w[k] + B_f q_{d+1}[k]    # w[k] = u[k] (d = 0) or q_d[k] (d >= 1)
    q_1[k+1] = u[k],  q_j[k+1] = q_{j-1}[k]

``B_s`` is B's structure rows (the force on the frame and slider, Eq. 4), ``B_f`` its filter rows
(the filter's input ``D_sa·force``, Eq. 8). At d = 0 this is exactly ``sampled_closed_loop``.

Written as ``A_d + B_d K V_d`` (no feed-through), so it is one :class:`Scenario` of the
constrained design (:func:`delay_scenarios`) with the gains of the design's G.
"""

from __future__ import annotations

import numpy as np

from pcatmd_control.config.robustness_config import MAX_COMMAND_DELAY_SAMPLES
from pcatmd_control.design.output_feedback import Scenario
from pcatmd_control.model.complete_model import CompleteModel, PhaseGains

#: One ATMD's gains, or every ATMD's.
Gains = PhaseGains | tuple[PhaseGains, ...]

__all__ = ["MAX_COMMAND_DELAY_SAMPLES", "delay_margin", "delay_margin_report", "delay_scenarios",
           "delayed_loop_matrices", "delayed_sampled_loop", "delayed_spectral_radii"]


def delayed_loop_matrices(model: CompleteModel, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A_d, B_d, V_d)`` of the loop with the command held d extra samples (module docstring):
    the closed loop is ``A_d + B_d·K·V_d`` for the local gains K (m×2m, Eq. 12)."""
    if d < 0:
        raise ValueError(f"d: a number of samples >= 0, got {d}")
    n, m, ns = model.n_states, model.n_atmds, model.structure.n_states
    B_s = np.zeros_like(model.B)
    B_s[:ns] = model.B[:ns]
    B_f = model.B - B_s
    N = n + m * (d + 1)

    def q(j: int) -> slice:  # columns / rows of q_j = u[k-j], j = 1..d+1
        return slice(n + m * (j - 1), n + m * j)

    A_d = np.zeros((N, N))
    A_d[:n, :n] = model.A
    A_d[:n, q(d + 1)] += B_f
    if d >= 1:
        A_d[:n, q(d)] += B_s
    for j in range(2, d + 2):
        A_d[q(j), q(j - 1)] = np.eye(m)
    B_d = np.zeros((N, m))
    B_d[q(1)] = np.eye(m)
    if d == 0:
        B_d[:n] = B_s
    V_d = np.zeros((2 * m, N))
    V_d[:, :n] = model.output_matrix()
    V_d[:, q(d + 1)] = model.output_feedthrough()
    return A_d, B_d, V_d


def delayed_sampled_loop(model: CompleteModel, gains: Gains, d: int) -> np.ndarray:
    """The sampled closed loop with the command held d extra samples (``d = 0``:
    :meth:`CompleteModel.sampled_closed_loop`)."""
    A_d, B_d, V_d = delayed_loop_matrices(model, d)
    return A_d + B_d @ model.local_gain_matrix(gains) @ V_d


def delayed_spectral_radii(model: CompleteModel, gains: Gains,
                           max_d: int) -> list[float]:
    """``max|λ|`` of :func:`delayed_sampled_loop` for d = 0..max_d."""
    return [model.spectral_radius(delayed_sampled_loop(model, gains, d)) for d in range(max_d + 1)]


def delay_margin(model: CompleteModel, gains: Gains,
                 max_d: int = MAX_COMMAND_DELAY_SAMPLES, limit: float = 1.0) -> int | None:
    """The largest d such that the loop is stable (spectral radius < ``limit``) for every delay
    0..d, searched up to ``max_d``; -1 when it is not even at d = 0; None when stable at every d
    searched (the margin is at least ``max_d``)."""
    for d in range(max_d + 1):
        if not model.spectral_radius(delayed_sampled_loop(model, gains, d)) < limit:
            return d - 1
    return None


def delay_margin_report(model: CompleteModel, gains: Gains,
                        max_d: int = MAX_COMMAND_DELAY_SAMPLES) -> dict:
    """JSON-ready: the delay margin in samples and ms (``at_least`` when stable at every d up to
    ``max_d``) and the spectral radius of the delayed loop at each d = 0..max_d."""
    radii = delayed_spectral_radii(model, gains, max_d)
    margin = -1
    for r in radii:
        if not r < 1.0:
            break
        margin += 1
    dt_ms = 1000.0 * model.dt
    return {
        "samples": margin, "ms": round(margin * dt_ms, 6) if margin >= 0 else None,
        "at_least": margin == max_d, "searched_up_to_samples": max_d,
        "spectral_radius_by_delay": [round(float(r), 6) for r in radii],
    }


def delay_scenarios(model: CompleteModel, max_d: int, limit: float) -> list[Scenario]:
    """The delayed sampled loops d = 0..max_d as design constraints: each one's spectral radius
    under ``limit`` at the design's gains (``K = G (I + F G)⁻¹``, Eq. 13 inverted, applied with
    no feed-through: the sampled loop has no algebraic loop). Shared by the one-ATMD robust design
    and the decentralised design of N ATMDs (both through ``gain_design.robust_scenarios``)."""
    F_nom = model.output_feedthrough()
    m = model.n_atmds
    out = []
    for d in range(max_d + 1):
        A_d, B_d, V_d = delayed_loop_matrices(model, d)
        out.append(Scenario(f"command delay {d} sample{'s' if d != 1 else ''}", A_d, B_d, V_d,
                            np.zeros((2 * m, m)), F_nom, np.ones((m, 2 * m)), limit))
    return out


def delay_margin_section(model: CompleteModel, gain_sets: dict[str, Gains | None], required: int,
                         max_d: int = MAX_COMMAND_DELAY_SAMPLES) -> dict:
    """``delay_margin`` of ``pcatmd design --json``: what the design had to keep (D, samples), the
    sample time, and :func:`delay_margin_report` per gain set (None for a set left out)."""
    out: dict = {"required_samples": int(required), "sample_time_ms": 1000.0 * model.dt,
                 "model": "sampled closed loop (structure, filter, the loop the nodes run), the command held "
                          "d extra samples (a real-time deadline miss holds the previous command)"}
    for name, gains in gain_sets.items():
        out[name] = None if gains is None else delay_margin_report(model, gains, max_d)
    return out


def delay_margin_lines(section: dict) -> list[str]:
    """The design report's lines for :func:`delay_margin_section`."""
    D = section["required_samples"]
    lines = [f"delay margin (the command held d extra samples of {section['sample_time_ms']:g} ms; "
             f"required: stable for d = 0..{D}):"]
    for name, rep in section.items():
        if not isinstance(rep, dict):
            continue
        if rep["samples"] < 0:
            text = "none: unstable even without delay"
        else:
            more = " or more" if rep["at_least"] else ""
            text = f"{rep['samples']} samples{more} ({rep['ms']:g} ms{more})"
        radii = ", ".join(f"{r:.4f}" for r in rep["spectral_radius_by_delay"][: max(D, 3) + 2])
        lines.append(f"  {name.replace('_', ' '):16s} {text}; spectral radius at d = 0, 1, ...: {radii}")
    return lines
