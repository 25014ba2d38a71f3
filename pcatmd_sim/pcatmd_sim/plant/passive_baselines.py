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
    optimal_passive_limited,
    tuned_system,
    tuning_of,
    warburton_start,
)
from pcatmd_control.design.response_limits import ResponseLimits
from pcatmd_control.model.building import Atmd, BuildingWithAtmds

#: Variant key -> what it is, as the table prints it.
VARIANTS = {
    "configured": "same device, configured tuning",
    "warburton": "same device, Warburton closed form on md + mi",
    "h2_optimal": "same device, H2-optimal",
    "md_only": "slider mass md only, H2-optimal",
    "h2_optimal_limited": "same device, H2-optimal within the stroke limit",
    "md_only_limited": "slider mass md only, H2-optimal within the stroke limit",
}


@dataclass(frozen=True)
class Variant:
    """One passive baseline: its key, the tuned system and the H2 cost it reaches."""

    key: str
    system: BuildingWithAtmds
    h2: float


def variants(system: BuildingWithAtmds, weight: float = 1.0, limits: ResponseLimits | None = None
             ) -> list[Variant]:
    """The passive variants of ``system`` on Sec. 4.5's energy weight ``weight``; with a stroke limit
    in ``limits`` also both H2 optima subject to ``peak_factor·σ_stroke ≤ stroke_peak_m`` under the
    design excitation (white ground acceleration of one-sided PSD G0, two-sided intensity G0/2), as
    the active design imposes it (:func:`pcatmd_control.design.passive_tuning.optimal_passive_limited`)."""
    Q = energy_weight(system, weight)
    same = optimal_passive(system, Q)
    md_only = replace(system, atmds=tuple(Atmd(a.floor, a.slider_mass, 0.0, a.stiffness, a.damping)
                                          for a in system.atmds))
    md_opt = optimal_passive(md_only, Q)
    closed = tuned_system(system, warburton_start(system))
    out = [("configured", system), ("warburton", closed), ("h2_optimal", same.system),
           ("md_only", md_opt.system)]
    if limits is not None and limits.stroke_rms_m is not None:
        intensity = limits.ground_psd_m2_s3 / 2.0
        for key, sys_k, opt in (("h2_optimal_limited", system, same), ("md_only_limited", md_only, md_opt)):
            lim = optimal_passive_limited(sys_k, Q, limits.stroke_rms_m, intensity, opt.tunings)
            out.append((key, lim.system))
    return [Variant(k, s, h2_cost(s, Q)) for k, s in out]


def limit_violations(row: dict[str, Any], limits: ResponseLimits | None) -> list[str]:
    """What ``row`` exceeds on any of its records, one phrase each: the peak stroke over
    ``stroke_peak_m`` and, for an active row (any commanded force), the peak motor force
    ``u + kd·s + cd·ṡ`` over ``motor_force_peak_n`` and the peak command u over ``force_peak_n``
    (a passive device's spring and dashpot are no motor). Empty without limits or when every
    record keeps them."""
    if limits is None:
        return []
    per = row["records"]
    out = []
    active = any(r["peak_command_n"] > 0 for r in per.values())
    for key, lim, unit, applies, what in (
            ("peak_stroke_m", limits.stroke_peak_m, "m", True, "stroke"),
            ("peak_device_force_n", getattr(limits, "motor_force_peak_n", None), "N", active, "motor force"),
            ("peak_command_n", limits.force_peak_n, "N", active, "commanded force")):
        if lim is None or not applies:
            continue
        over = [n for n, r in per.items() if r[key] > lim]
        if over:
            worst = max(per[n][key] for n in over)
            out.append(f"{what} {worst:.4g} {unit} > {lim:.4g} {unit} on {len(over)} of {len(per)} records")
    return out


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
    every curve of a trade-off (the rows need only its :func:`reference_of`)."""
    return {name: simulate(specimen, xg, "uncontrolled") for name, xg in records}


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


@dataclass(frozen=True)
class Reference:
    """What :func:`record_row` divides by: the uncontrolled run's (sliders locked) peak and RMS
    absolute acceleration (m/s²) of the roof and of each floor (floor 1 first)."""

    roof_peak: float
    roof_rms: float
    floors_peak: np.ndarray
    floors_rms: np.ndarray


def reference_of(unc: Any) -> Reference:
    """:class:`Reference` of one uncontrolled response (:func:`uncontrolled`)."""
    return Reference(np.max(np.abs(unc.roof_abs_accel)), _rms(unc.roof_abs_accel),
                     np.max(np.abs(unc.floor_abs_accel), axis=0), _rms(unc.floor_abs_accel))


def record_row(resp: Any, ref: Reference, system: BuildingWithAtmds) -> dict[str, float]:
    """RL1/RL2 (%) of the roof's absolute acceleration and of the worst floor's (the smallest
    reduction over floors) against the uncontrolled ``ref`` (:func:`reference_of`), peak stroke
    (m), peak commanded force u (N) and peak whole device force (N, :func:`device_force`) of one
    record."""
    roof, floors = resp.roof_abs_accel, resp.floor_abs_accel
    rl1_f = 100.0 * (1.0 - np.max(np.abs(floors), axis=0) / ref.floors_peak)
    rl2_f = 100.0 * (1.0 - _rms(floors) / ref.floors_rms)
    return {
        "roof_rl1_pct": float(100.0 * (1.0 - np.max(np.abs(roof)) / ref.roof_peak)),
        "roof_rl2_pct": float(100.0 * (1.0 - _rms(roof) / ref.roof_rms)),
        "worst_floor_rl1_pct": float(np.min(rl1_f)),
        "worst_floor_rl2_pct": float(np.min(rl2_f)),
        "peak_stroke_m": float(np.max(np.abs(resp.stroke))),
        "peak_command_n": float(np.max(np.abs(resp.force))),
        "peak_device_force_n": float(np.max(np.abs(device_force(resp, system)))),
    }


@dataclass(frozen=True)
class RecordSet:
    """What every worker of a comparison holds (sent once): the specimen and the records' names
    and ground motions (m/s² at the specimen's Δt)."""

    specimen: Specimen
    names: tuple[str, ...]
    motions: tuple[Any, ...]


def reference_job(records: RecordSet, i: int) -> Reference:
    """:func:`reference_of` the uncontrolled run of record ``i`` (a job of :class:`RecordRuns`)."""
    from pcatmd_sim.plant.offline import simulate

    return reference_of(simulate(records.specimen, records.motions[i], "uncontrolled"))


def record_job(records: RecordSet, job: tuple) -> dict[str, Any]:
    """One ``(record index, specimen or None for the comparison's, case, simulate's keyword
    arguments, Reference)`` through the offline simulator (a job of :class:`RecordRuns`): only
    figures travel back, never histories: ``row`` (:func:`record_row`), ``u_sq`` (Σ u_i² over the
    samples, N², per ATMD) and ``samples`` (for an RMS command over every record)."""
    from pcatmd_sim.plant.offline import simulate

    i, specimen, case, kwargs, ref = job
    spec = specimen or records.specimen
    resp = simulate(spec, records.motions[i], case, **kwargs)
    return {"row": record_row(resp, ref, spec.system), "u_sq": np.sum(np.square(resp.force), axis=0),
            "samples": int(resp.force.shape[0])}


#: Simulations of every record that a full comparison runs, roughly: the reference, the passive
#: variants, the PCA-ATMD, four equal-effort searches (about 25 steps each) and the H2-matched LQR
#: (for :func:`pcatmd_sim.plant.workers.default_workers`).
FULL_RUNS = 1 + len(VARIANTS) + 1 + 4 * 25 + 1


class RecordRuns:
    """Every record of a comparison through one case at a time, the records spread over
    ``workers`` processes (:class:`pcatmd_sim.plant.workers.ProcessPool`, one BLAS thread each;
    1: this process): each row and each step of an equal-effort search is one :meth:`run`.
    The results do not depend on ``workers``: the same jobs, combined in record order.
    ``with RecordRuns(...) as runs:`` ends the workers on leaving."""

    def __init__(self, specimen: Specimen, records: Sequence[tuple[str, Any]], workers: int = 1) -> None:
        from pcatmd_sim.plant.workers import ProcessPool

        self.names = [n for n, _ in records]
        self.pool = ProcessPool(min(workers, len(self.names)),
                                RecordSet(specimen, tuple(self.names), tuple(xg for _, xg in records)))
        # The uncontrolled references are the first run's first batch (the workers start while
        # the caller tunes the passive devices).
        self._refs: list[Reference] | None = None

    @property
    def workers(self) -> int:
        """Processes the records run on."""
        return self.pool.workers

    def __enter__(self) -> RecordRuns:
        return self

    def __exit__(self, *exc: object) -> None:
        self.pool.close()

    def run(self, case: str, specimen: Specimen | None = None,
            on_result: Callable[[int], None] | None = None, **kwargs: Any) -> list[dict[str, Any]]:
        """:func:`record_job` of every record in order (``specimen``: a variant of the
        comparison's; ``kwargs``: :func:`pcatmd_sim.plant.offline.simulate`'s, e.g. ``gains``,
        ``lqr_gain``); ``on_result(k)`` as the k-th result arrives."""
        if self._refs is None:
            self._refs = self.pool.map(reference_job, range(len(self.names)))
        jobs = [(i, specimen, case, kwargs, ref) for i, ref in enumerate(self._refs)]
        return self.pool.map(record_job, jobs, on_result)

    def rows(self, figures: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
        """Each record's :func:`record_row`, by name, of one :meth:`run`."""
        return {n: f["row"] for n, f in zip(self.names, figures, strict=True)}


#: Figures of :func:`record_row` that are a reduction RL (%): their dispersion is that of the
#: response ratio controlled/uncontrolled = 1 − RL/100.
REDUCTIONS = ("roof_rl1_pct", "roof_rl2_pct", "worst_floor_rl1_pct", "worst_floor_rl2_pct")


def dispersion(key: str, vals: np.ndarray) -> float | None:
    """β, the standard deviation of the natural log over the records (FEMA P695's record-to-record
    dispersion, sample std): of the response ratio ``1 − RL/100`` for a reduction, of the value
    itself for a peak (m, N). None where a value is not positive (a ratio ≥ 2 or a zero force)."""
    x = 1.0 - vals / 100.0 if key in REDUCTIONS else vals
    if vals.size < 2 or not np.all(x > 0):
        return None
    return float(np.std(np.log(x), ddof=1))


def summary(per: dict[str, dict[str, float]]) -> dict[str, dict[str, float | None]]:
    """Mean, median, standard deviation and β (:func:`dispersion`) over the records of every
    figure of :func:`record_row`."""
    keys = next(iter(per.values())).keys()
    stats: dict[str, dict[str, float | None]] = {}
    for k in keys:
        vals = np.array([per[n][k] for n in per])
        stats[k] = {"mean": float(np.mean(vals)), "median": float(np.median(vals)),
                    "std": float(np.std(vals, ddof=1)) if vals.size > 1 else 0.0,
                    "beta": dispersion(k, vals)}
    return stats


def passive_baselines(specimen: Specimen, runs: RecordRuns,
                      progress: Callable[[str], None] | None = None, design_psd: float | None = None
                      ) -> list[dict[str, Any]]:
    """One row per variant: its devices' tunings, H2 cost, per-record figures and their mean,
    median and standard deviation over the records of ``runs`` (:class:`RecordRuns`, against
    their uncontrolled runs). ``design_psd`` (m²/s³, one-sided): the design excitation the stroke limit
    is imposed under, in place of the config's ``ground_psd_m2_s3`` (a suite at a design level:
    :func:`pcatmd_sim.ground_motions.suite.design_psd`)."""
    from pcatmd_control.design.progress import report

    system = specimen.system
    f1 = float(system.building.natural_frequencies_hz()[0])
    limits = specimen.design.response_limits
    if limits is not None and design_psd is not None:
        limits = replace(limits, ground_psd_m2_s3=float(design_psd))
    found = variants(system, specimen.design.structure_weight, limits)
    rows = []
    for v in found:
        if progress is not None:
            progress(f"{VARIANTS[v.key]}: {len(runs.names)} records")
        per = runs.rows(runs.run("passive", replace(specimen, system=v.system),
                                 on_result=lambda k, label=VARIANTS[v.key]: report(label, k, unit="record")))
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


#: The pairs of passive baselines :func:`paired_differences` compares: (better candidate, reference).
PASSIVE_PAIRS = (("h2_optimal", "configured"), ("md_only", "h2_optimal"), ("warburton", "configured"),
                 ("md_only_limited", "md_only"))


def paired(per_a: dict[str, dict[str, float]], per_b: dict[str, dict[str, float]], a: str, b: str,
           key: str = "roof_rl2_pct") -> dict[str, Any]:
    """The per-record differences ``a − b`` of ``key`` (points) over the records both have: mean,
    standard deviation, the records where ``a`` is better, the two-sided Wilcoxon signed-rank
    p-value (a paired test over the records: is the difference larger than the record-to-record
    scatter?) and that answer as a sentence. No p-value with fewer than 6 records (the test cannot
    reach 5 % below that)."""
    from scipy.stats import wilcoxon

    names = [n for n in per_a if n in per_b]
    d = np.array([per_a[n][key] - per_b[n][key] for n in names])
    p = float(wilcoxon(d).pvalue) if d.size >= 6 and np.any(d != 0) else None
    mean = float(np.mean(d)) if d.size else 0.0
    verdict = ("too few records for a paired test" if p is None else
               f"{a} is {'better' if mean > 0 else 'worse'} than {b} by more than the record-to-record "
               f"scatter" if p < 0.05 else
               f"the difference between {a} and {b} is NOT larger than the record-to-record scatter")
    return {"better": a, "than": b, "key": key, "records": int(d.size), "mean_difference": mean,
            "std_difference": float(np.std(d, ddof=1)) if d.size > 1 else 0.0,
            "records_better": int(np.sum(d > 0)), "wilcoxon_p": p, "verdict": verdict}


def paired_differences(rows: Sequence[dict[str, Any]], key: str = "roof_rl2_pct") -> list[dict[str, Any]]:
    """:func:`paired` for each pair of :data:`PASSIVE_PAIRS` and for the PCA-ATMD against every
    other row present."""
    by = {r["variant"]: r for r in rows}
    pairs = list(PASSIVE_PAIRS)
    if "pca_atmd" in by:
        pairs += [("pca_atmd", v) for v in by if v != "pca_atmd"]
    return [paired(by[a]["records"], by[b]["records"], a, b, key) for a, b in pairs if a in by and b in by]


def format_pairs(pairs: Sequence[dict[str, Any]]) -> str:
    """One line per pair: mean (std) difference, how many records, the p-value and what it says."""
    lines = []
    for p in pairs:
        pv = p["wilcoxon_p"]
        lines.append(f"{p['better']} - {p['than']}: {p['key']} "
                     f"{p['mean_difference']:+.2f} points on average (std {p['std_difference']:.2f}), "
                     f"better on {p['records_better']} of {p['records']} records"
                     + ("" if pv is None else f", Wilcoxon p = {pv:.2g}") + f": {p['verdict']}")
    return "\n".join(lines)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a markdown table (``!`` before a row that exceeds a limit on some record,
    :func:`limit_violations`): roof RL2's mean, median and β (of the response ratio,
    :func:`dispersion`) over the records, the median and β of the peak stroke, means else; the H2
    cost relative to the first row's where a row has one."""
    head = ("| baseline | setting | H2 cost (rel.) | roof RL1 % | roof RL2 % mean / median (β) | "
            "worst-floor RL2 % | peak stroke cm median (β) | peak u N | peak device force N |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    h0 = next((r["h2_cost"] for r in rows if "h2_cost" in r), None)
    for r in rows:
        s = r["stats"]
        rl2 = s["roof_rl2_pct"]
        h2 = f"{r['h2_cost'] / h0:.3f}" if "h2_cost" in r and h0 else "—"
        mark = "! " if r.get("exceeds") else ""
        lines.append(
            f"| {mark}{r['label']} | {r['setting']} | {h2} | {s['roof_rl1_pct']['mean']:.1f} | "
            f"{rl2['mean']:.1f} / {rl2['median']:.1f} ({_beta(rl2)}) | "
            f"{s['worst_floor_rl2_pct']['mean']:.1f} | {100 * s['peak_stroke_m']['median']:.2f} "
            f"({_beta(s['peak_stroke_m'])}) | "
            f"{s['peak_command_n']['mean']:.4g} | {s['peak_device_force_n']['mean']:.4g} |")
    return "\n".join(lines)


def _beta(stat: dict[str, Any]) -> str:
    return "—" if stat.get("beta") is None else f"{stat['beta']:.2f}"
