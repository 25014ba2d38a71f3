"""Active baselines at equal effort, beside the PCA-ATMD itself: a full-state LQR driving the same
actuators, and a decentralised static output feedback on each unit's own local sensors (the
PCA-ATMD's: its floor's absolute acceleration, its stroke and stroke velocity;
:mod:`pcatmd_sim.plant.local_feedback`), each family's weight chosen so that it needs the same peak
motor force (or the same RMS commanded force) as the PCA-ATMD over the same records. The paper's
H2-matched LQR (Sec. 4.6) is kept as a labelled extra row: matching the H2 norm makes equal RMS
reductions true by construction.

Every row is linear and noise-free (no clamp, no interlock, no accelerometer noise): the LQR sees
every state exactly, so this is the most favourable case for it and a bound, not a lab result; the
local-sensor feedback sees what a PCA-ATMD unit sees, unfiltered and noise-free.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.lqr import lqr_gain
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.local_feedback import LocalFeedback, describe, local_sof
from pcatmd_sim.plant.passive_baselines import RecordRuns, summary

#: log10 of the LQR weight scale searched for an equal effort.
LOG_Q_RANGE = (-8.0, 10.0)


def peak_motor_force(figures: Sequence[dict[str, Any]]) -> float:
    """Largest |u + kd·s + cd·ṡ| (N) of any ATMD over the records of one
    :meth:`pcatmd_sim.plant.passive_baselines.RecordRuns.run`: the motor's whole force."""
    return max(f["row"]["peak_device_force_n"] for f in figures)


def rms_command(figures: Sequence[dict[str, Any]]) -> float:
    """Largest RMS (N) of any ATMD's commanded force u over all samples of the records of one
    :meth:`pcatmd_sim.plant.passive_baselines.RecordRuns.run` (Σ u² over Σ samples, in record order)."""
    u_sq = np.sum([f["u_sq"] for f in figures], axis=0)
    return float(np.max(np.sqrt(u_sq / sum(f["samples"] for f in figures))))


def equal_effort(run: Callable[[np.ndarray], list[dict[str, Any]]], gain_at: Callable[[float], np.ndarray],
                 effort: Callable[[list[dict[str, Any]]], float], target: float, rel_tol: float = 1e-3,
                 what: str = "lqr") -> tuple[np.ndarray, float, float, list[dict[str, Any]]]:
    """``(K, q_scale, effort reached, figures)`` of the state feedback ``gain_at(log10 q)``
    (``u = −K z_s``) whose ``effort`` over the records equals ``target``: ``run(K)`` is every
    record's figures at ``K`` (:meth:`pcatmd_sim.plant.passive_baselines.RecordRuns.run`, on
    every core it has), those of the result are returned. A scan of ``log10(q_scale)`` over
    :data:`LOG_Q_RANGE` for the first crossing, then bisection to ``rel_tol`` of the target.
    Effort grows with the weight on the structure. A family that cannot give the target anywhere
    in the range (a static law on local sensors tops out) returns its strongest setting: ``effort
    reached`` below ``target`` then says so, and the row is labelled with it. Each step is a
    progress line (:func:`pcatmd_control.design.progress.report`, stage ``what``)."""
    from pcatmd_control.design.progress import report

    steps = 0

    def at(log_q: float) -> tuple[np.ndarray, float, list[dict[str, Any]]]:
        nonlocal steps
        K = gain_at(log_q)
        figures = run(K)
        e = effort(figures)
        steps += 1
        report(f"{what}: {e:.4g} N at q_scale {10.0**log_q:.4g} (target {target:.4g} N)", steps, unit="step")
        return K, e, figures

    grid = np.linspace(*LOG_Q_RANGE, 19)
    prev = None
    strongest: tuple[np.ndarray, float, float, list[dict[str, Any]]] | None = None
    for q in grid:
        try:
            K, e, figs = at(float(q))
        except PcatmdError:
            continue
        if strongest is None or e > strongest[2]:
            strongest = (K, 10.0 ** float(q), e, figs)
        if e >= target:
            if prev is None:
                return K, 10.0**q, e, figs
            lo, hi = prev, float(q)
            best = (K, float(q), e, figs)
            while True:
                mid = 0.5 * (lo + hi)
                K_m, e_m, figs_m = at(mid)
                if e_m >= target:
                    hi, best = mid, (K_m, mid, e_m, figs_m)
                else:
                    lo = mid
                if abs(best[2] - target) <= rel_tol * target or hi - lo < 1e-9:
                    return best[0], 10.0 ** best[1], best[2], best[3]
        prev = float(q)
    if strongest is not None:
        return strongest
    raise PcatmdError(f"{what}: no weight in 1e{LOG_Q_RANGE[0]:g}..1e{LOG_Q_RANGE[1]:g} needs the target "
                      f"effort {target:.4g} N")


def lqr_family(specimen: Specimen) -> Callable[[float], np.ndarray]:
    """``log10 q -> K`` of the full-state LQR (:func:`pcatmd_control.design.lqr.lqr_gain`)."""
    sm = specimen.structure_model()
    return lambda log_q: lqr_gain(specimen, 10.0**log_q, sm)


def sof_family(specimen: Specimen) -> tuple[Callable[[float], np.ndarray], dict[float, LocalFeedback]]:
    """``log10 q -> K_eq`` of the decentralised local-sensor output feedback
    (:func:`pcatmd_sim.plant.local_feedback.local_sof`), each design warm-started from the one at
    the nearest weight already designed (a continuation along q: the problem is not convex), and
    the designs by ``log10 q``."""
    sm = specimen.structure_model()
    done: dict[float, LocalFeedback] = {}

    def at(log_q: float) -> np.ndarray:
        if log_q not in done:
            near = min(done, key=lambda k: abs(k - log_q)) if done else None
            done[log_q] = local_sof(specimen, 10.0**log_q, sm, None if near is None else done[near].gains)
        return done[log_q].lqr_gain

    return at, done


#: The equal-effort families: key prefix, label, the gain family of :func:`active_rows`.
FAMILIES = (("lqr", "LQR full state"), ("sof", "local-sensor output feedback, decentralised"))


def active_rows(specimen: Specimen, gains: Sequence[PhaseGains], runs: RecordRuns,
                matched_K: np.ndarray | None = None, progress: Callable[[str], None] | None = None
                ) -> list[dict[str, Any]]:
    """The PCA-ATMD at ``gains``; the full-state LQR and the decentralised local-sensor output
    feedback (:mod:`pcatmd_sim.plant.local_feedback`) each at the PCA-ATMD's peak motor force and at
    its RMS commanded force; and, given ``matched_K``, the H2-matched LQR. Each row carries
    per-record figures and their stats over the records of ``runs``
    (:class:`pcatmd_sim.plant.passive_baselines.RecordRuns`, against their uncontrolled runs)."""
    say = progress or (lambda _line: None)
    n = len(runs.names)
    pca = runs.run("pca_atmd", gains=list(gains))
    rows = [_row("pca_atmd", "PCA-ATMD (designed gains)",
                 "; ".join(f"Ga {g.Ga:.4g}, ga {g.ga:.4g}" for g in gains), runs, pca)]
    peak = peak_motor_force(pca)
    rms = rms_command(pca)
    floors = [a.floor for a in specimen.system.atmds]

    def run_lqr(K: np.ndarray) -> list[dict[str, Any]]:
        return runs.run("lqr", lqr_gain=K)

    for fam, fam_label in FAMILIES:
        if fam == "lqr":
            gain_at, designs = lqr_family(specimen), None
        else:
            gain_at, designs = sof_family(specimen)
        for key, label, effort, target in (
                ("equal_peak", "equal peak motor force", peak_motor_force, peak),
                ("equal_rms", "equal RMS command", rms_command, rms)):
            full = f"{fam_label}, {label}"
            say(f"{full}: searching the weight for {target:.4g} N over {n} record(s)")
            K, q, reached, figs = equal_effort(run_lqr, gain_at, effort, target, what=full)
            if reached < target * (1.0 - 1e-2):
                full += f" (tops out at {reached / target:.0%} of it)"
                say(f"{full}: no weight gives the target; its strongest setting is the row")
            setting = f"q_scale {q:.4g} ({reached:.4g} N)"
            extra: dict[str, Any] = {"q_scale": q, "family": fam}
            if designs is not None:
                d = next(v for v in designs.values() if v.lqr_gain is K)
                setting += "; " + describe(d, floors)
                extra["local_gains"] = d.gains.tolist()
            rows.append(_row(f"{fam}_{key}", full, setting, runs, figs) | extra)
    if matched_K is not None:
        rows.append(_row("lqr_h2_matched", "LQR full state, H2-matched (paper Sec. 4.6; extra)",
                         "H2 of roof acc. = PCA-ATMD's", runs, run_lqr(matched_K)))
    return rows


def _row(key: str, label: str, setting: str, runs: RecordRuns, figures: Sequence[dict[str, Any]]
         ) -> dict[str, Any]:
    per = runs.rows(figures)
    return {"variant": key, "label": label, "setting": setting, "records": per, "stats": summary(per)}
