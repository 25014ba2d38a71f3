"""Passive baselines tuned as well as the method: the same devices passive, tuned by a closed form
and by the numerical optimum of the design's H2 cost, and a passive TMD of the real absorbing mass
only (the slider, md: the ball screw's rotating inertia mi takes no ground load), on the seven
records of ``--record all`` (:mod:`pcatmd_control.design.passive_tuning`; docs/baselines.md).

Each variant is the building with every device's spring and dashpot set by that variant's tuning
and no active force, simulated by the offline simulator's ``passive`` case against the
uncontrolled reference (sliders locked: the paper's 'w/o control').
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.passive_tuning import (
    energy_weight,
    h2_cost,
    optimal_passive,
    tuned_system,
    tuning_of,
    warburton_start,
)
from pcatmd_control.model.building import Atmd, BuildingWithAtmds

#: Variant key -> what it is, as the table prints it.
VARIANTS = {
    "configured": "same device, configured tuning",
    "warburton": "same device, Warburton closed form on md + mi",
    "h2_optimal": "same device, H2-optimal",
    "md_only": "slider mass md only, H2-optimal",
}


@dataclass(frozen=True)
class Variant:
    """One passive baseline: its key, the tuned system and the H2 cost it reaches."""

    key: str
    system: BuildingWithAtmds
    h2: float


def variants(system: BuildingWithAtmds, weight: float = 1.0) -> list[Variant]:
    """The four passive variants of ``system`` on Sec. 4.5's energy weight ``weight``."""
    Q = energy_weight(system, weight)
    same = optimal_passive(system, Q)
    md_only = replace(system, atmds=tuple(Atmd(a.floor, a.slider_mass, 0.0, a.stiffness, a.damping)
                                          for a in system.atmds))
    md_opt = optimal_passive(md_only, Q)
    closed = tuned_system(system, warburton_start(system))
    out = [("configured", system), ("warburton", closed), ("h2_optimal", same.system),
           ("md_only", md_opt.system)]
    return [Variant(k, s, h2_cost(s, Q)) for k, s in out]


def device_force(resp: Any, system: BuildingWithAtmds) -> np.ndarray:
    """Each device's whole force ``u + kd·s + cd·ṡ`` (N), (n, m), by
    :func:`pcatmd_sim.plant.metrics.motor_force`: for a passive device (u = 0) its spring and
    dashpot, for an active one what the motor delivers."""
    from pcatmd_sim.plant.metrics import motor_force

    return np.column_stack([motor_force(resp.stroke[:, i], resp.rel_velocity[:, i], resp.force[:, i], a)
                            for i, a in enumerate(system.atmds)])


def uncontrolled(specimen: Specimen, records: Sequence[tuple[str, Any]], simulate: Callable[..., Any]
                 ) -> dict[str, Any]:
    """The uncontrolled reference (sliders locked) of every record, by name: simulated once for
    every row and curve of a comparison."""
    return {name: simulate(specimen, xg, "uncontrolled") for name, xg in records}


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


def record_row(resp: Any, unc: Any, system: BuildingWithAtmds) -> dict[str, float]:
    """RL1/RL2 (%) of the roof's absolute acceleration and of the worst floor's (the smallest
    reduction over floors), peak stroke (m), peak commanded force u (N) and peak whole device force
    (N, :func:`device_force`) of one record."""
    roof, roof_u = resp.roof_abs_accel, unc.roof_abs_accel
    floors, floors_u = resp.floor_abs_accel, unc.floor_abs_accel
    rl1_f = 100.0 * (1.0 - np.max(np.abs(floors), axis=0) / np.max(np.abs(floors_u), axis=0))
    rl2_f = 100.0 * (1.0 - _rms(floors) / _rms(floors_u))
    return {
        "roof_rl1_pct": float(100.0 * (1.0 - np.max(np.abs(roof)) / np.max(np.abs(roof_u)))),
        "roof_rl2_pct": float(100.0 * (1.0 - _rms(roof) / _rms(roof_u))),
        "worst_floor_rl1_pct": float(np.min(rl1_f)),
        "worst_floor_rl2_pct": float(np.min(rl2_f)),
        "peak_stroke_m": float(np.max(np.abs(resp.stroke))),
        "peak_command_n": float(np.max(np.abs(resp.force))),
        "peak_device_force_n": float(np.max(np.abs(device_force(resp, system)))),
    }


def summary(per: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """Mean, median and standard deviation over the records of every figure of :func:`record_row`."""
    keys = next(iter(per.values())).keys()
    stats = {}
    for k in keys:
        vals = np.array([per[n][k] for n in per])
        stats[k] = {"mean": float(np.mean(vals)), "median": float(np.median(vals)),
                    "std": float(np.std(vals, ddof=1)) if vals.size > 1 else 0.0}
    return stats


def passive_baselines(specimen: Specimen, records: Sequence[tuple[str, np.ndarray]],
                      simulate: Callable[..., Any], unc: dict[str, Any],
                      progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """One row per variant: its devices' tunings, H2 cost, per-record figures and their mean,
    median and standard deviation over ``records`` (``(name, ground acceleration m/s² at the
    specimen's Δt)``) against ``unc`` (:func:`uncontrolled`). ``simulate(specimen, xg, case)`` is
    the offline simulator."""
    system = specimen.system
    f1 = float(system.building.natural_frequencies_hz()[0])
    found = variants(system, specimen.design.structure_weight)
    rows = []
    for v in found:
        if progress is not None:
            progress(f"{VARIANTS[v.key]}: {len(records)} records")
        spec_v = replace(specimen, system=v.system)
        per = {name: record_row(simulate(spec_v, xg, "passive"), unc[name], v.system) for name, xg in records}
        devices = [{"floor": a.floor, "slider_mass_kg": a.slider_mass, "inertial_mass_kg": a.inertial_mass,
                    "frequency_ratio": tuning_of(a).frequency_hz / f1,
                    "damping_ratio": tuning_of(a).damping_ratio} for a in v.system.atmds]
        rows.append({
            "variant": v.key, "label": VARIANTS[v.key], "h2_cost": v.h2,
            "setting": "; ".join(f"f/f1 {d['frequency_ratio']:.3f}, ζ {d['damping_ratio']:.3f}"
                                 for d in devices),
            "devices": devices, "records": per, "stats": summary(per),
        })
    return rows


#: The pairs :func:`paired_differences` compares: (better candidate, reference).
PAIRS = (("h2_optimal", "configured"), ("md_only", "h2_optimal"), ("warburton", "configured"),
         ("pca_atmd", "h2_optimal"), ("pca_atmd", "md_only"), ("pca_atmd", "lqr_equal_peak"),
         ("pca_atmd", "lqr_equal_rms"))


def paired_differences(rows: Sequence[dict[str, Any]], key: str = "roof_rl2_pct") -> list[dict[str, Any]]:
    """For each pair of :data:`PAIRS`, the per-record differences of ``key`` (points): their mean,
    the records where the first is better, and the two-sided Wilcoxon signed-rank p-value (a paired
    test over the records: is the difference larger than the record-to-record scatter?). No
    p-value with fewer than 6 records (the test cannot reach 5 % below that)."""
    from scipy.stats import wilcoxon

    by = {r["variant"]: r for r in rows}
    out = []
    for a, b in PAIRS:
        if a not in by or b not in by:
            continue
        names = list(by[a]["records"])
        d = np.array([by[a]["records"][n][key] - by[b]["records"][n][key] for n in names])
        p = float(wilcoxon(d).pvalue) if d.size >= 6 and np.any(d != 0) else None
        out.append({"better": a, "than": b, "key": key, "records": int(d.size),
                    "mean_difference": float(np.mean(d)), "records_better": int(np.sum(d > 0)),
                    "wilcoxon_p": p})
    return out


def format_pairs(pairs: Sequence[dict[str, Any]]) -> str:
    """One line per pair: mean difference, how many records, the p-value and what it says."""
    lines = []
    for p in pairs:
        pv = p["wilcoxon_p"]
        verdict = ("too few records for a paired test" if pv is None else
                   "larger than the record-to-record scatter" if pv < 0.05 else
                   "NOT larger than the record-to-record scatter")
        lines.append(f"{p['better']} - {p['than']}: {p['key']} "
                     f"{p['mean_difference']:+.2f} points on average, better on {p['records_better']} of "
                     f"{p['records']} records" + ("" if pv is None else f", Wilcoxon p = {pv:.2g}")
                     + f": {verdict}")
    return "\n".join(lines)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a markdown table: mean (median, std) of roof RL2 over the records, means else;
    the H2 cost relative to the first row's where a row has one."""
    head = ("| baseline | setting | H2 cost (rel.) | roof RL1 % | roof RL2 % mean (median, std) | "
            "worst-floor RL2 % | peak stroke cm | peak u N | peak device force N |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    h0 = next((r["h2_cost"] for r in rows if "h2_cost" in r), None)
    for r in rows:
        s = r["stats"]
        rl2 = s["roof_rl2_pct"]
        h2 = f"{r['h2_cost'] / h0:.3f}" if "h2_cost" in r and h0 else "—"
        lines.append(
            f"| {r['label']} | {r['setting']} | {h2} | {s['roof_rl1_pct']['mean']:.1f} | "
            f"{rl2['mean']:.1f} ({rl2['median']:.1f}, {rl2['std']:.1f}) | "
            f"{s['worst_floor_rl2_pct']['mean']:.1f} | {100 * s['peak_stroke_m']['mean']:.2f} | "
            f"{s['peak_command_n']['mean']:.4g} | {s['peak_device_force_n']['mean']:.4g} |")
    return "\n".join(lines)
