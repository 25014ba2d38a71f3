"""The results of a run, for any number of ATMDs, in two views (shared by ``simulate``,
``experiment`` and ``analyze``; pure, SI units): the paper's Table 5 (one ATMD on the roof: one
record's metrics as JSON, and the text table of ours beside the paper's), and the per-floor view
(every floor and every ATMD, :func:`per_floor_record_metrics`, :func:`format_per_floor_table`).

Every number is what its label says: a case that did not run has no row (``—`` in the PCA
columns when only the passive TMD ran), the commanded force u and the motor's force are two
columns (``u cmd``, ``motor``), a reduction ratio against an essentially zero uncontrolled
response is ``—``, and a peak beyond the specimen's limits is marked ``!``
(:mod:`pcatmd_sim.plant.metrics`).

The per-floor view, per case, against the uncontrolled run of the same record (every slider locked):

* the roof's RL1/RL2 of Eqs. 19-20 (what Table 5 reports), with the same keys as the one-ATMD JSON
  (``peak_abs_accel``, ``RL1_pct``, ...; ``peak_stroke_m``, ``peak_command_force_N`` and
  ``peak_motor_force_N`` are the largest over the ATMDs; RL None when the uncontrolled roof
  acceleration is below ``reference_floor``, as there);
* per floor j = 1..N: peak and RMS absolute acceleration and inter-storey drift, and RL1/RL2 of
  that floor's absolute acceleration against its own uncontrolled one;
* the *worst floor*: the floor with the smallest RL1 (and, separately, the smallest RL2) -- where the
  control does least; on a tall building that is not the roof in general;
* per ATMD: peak and RMS stroke, ``peak_force_N`` / ``rms_force_N`` = the commanded force u_i
  (Eq. 12; LQR: row i of -K z), and the force its motor delivers (``peak_motor_force_N``,
  :func:`pcatmd_sim.plant.metrics.motor_force`: u_i plus its virtual spring and damper);
* the benchmark criteria of :mod:`pcatmd_sim.plant.metrics` with the largest actuator: J3/J8 over
  the largest per-ATMD stroke, J4/J9 over the largest per-ATMD force (Spencer et al. take the
  maximum over actuators).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.law.interlock import InterlockSettings
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.failures import end_stop_impacts, interlock_trips, run_failures
from pcatmd_sim.plant.metrics import (
    CRITERIA_DOC,
    NO_LIMITS,
    ROOF_KEYS,
    CaseMetrics,
    building_weight,
    comparison_warnings,
    limit_violations,
    limits_missing,
    motor_force,
    record_metrics,
    reference_floor,
    violation_text,
)
from pcatmd_sim.plant.offline import CASES, Response, atmds_noise, simulate_all
from pcatmd_sim.plant.paper_results import TABLE5_AVERAGE_RL1_PCT, TABLE5_AVERAGE_RL2_PCT, paper_row

#: The roof's figures of a case in the record JSON (Table 5's columns and more).
CASE_KEYS = ROOF_KEYS

#: What each force field is (the JSON carries it as ``force_definitions``).
FORCE_DOC = {
    "peak_command_force_N": "peak |u|, the control force the controller commands (Eq. 12; LQR: -K z)",
    "peak_motor_force_N": "peak force the motor delivers to the slider: the force the plant applied "
                          "(after fallback/saturation, plus friction when on) plus the virtual spring "
                          "kd·stroke and damper cd·v_rel it makes (force mode); in servo-velocity mode the "
                          "motor loop's whole force",
}


@dataclass
class Assessment:
    """What stands beside a record's numbers: limit violations and comparison warnings."""

    violations: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    played_s: float | None = None
    record_s: float | None = None
    reference_floor: float = 0.0
    limits: dict[str, float | None] | None = None

    def json(self) -> dict[str, Any]:
        return {"played_duration_s": self.played_s, "record_duration_s": self.record_s,
                "limits": self.limits, "limit_violations": self.violations, "warnings": self.warnings,
                "rl_reference_floor_m_per_s2": self.reference_floor}

    def lines(self) -> list[str]:
        return [violation_text(v) for v in self.violations] + list(self.warnings)


def assess(metrics: dict[str, CaseMetrics], limits: Any, played_s: float | None, record_s: float | None,
           floor: float, extra_warnings: list[str] | None = None) -> Assessment:
    """Limit violations (:func:`metrics.limit_violations`) and the comparison warnings of one record."""
    unc = metrics["uncontrolled"].peak_abs_accel
    warnings = comparison_warnings(played_s, record_s, unc, floor) + list(extra_warnings or [])
    if limits_missing(limits):
        warnings.append(NO_LIMITS)
    return Assessment(limit_violations(metrics, limits), warnings, played_s, record_s, floor,
                      None if limits is None else limits.as_dict())


def simulate_record(
    specimen: Specimen,
    gm: Any,
    gains: PhaseGains | Sequence[PhaseGains],
    lqr_gain: np.ndarray | None,
    noise_seed: int | None,
    noise_std: float,
    force_limit: float | None = None,
    interlock: bool = True,
    saturate: Sequence[float] | None = None,
) -> tuple[dict, dict[str, CaseMetrics]]:
    """(responses by case, metrics by case) for one loaded record, any number of ATMDs: what
    ``pcatmd simulate`` shows in either view (the Table 5 view is the roof of these metrics, the
    per-floor view :meth:`CaseMetrics.per_floor`). The offline actuator is an ideal force
    actuator: each motor force is u_i plus the ATMD's virtual spring and damper.

    Each PCA-ATMD runs with the interlock its phase_controller_node runs
    (:func:`interlock_settings`: the motor force clamp at ``force_limit`` N, None = the specimen's
    ``motor_force_n``, ``inf`` = none; with ``interlock`` the stroke interlock and the divergence
    detector too), ATMD i's accelerometer noise has seed ``noise_seed + i``
    (:func:`pcatmd_sim.plant.offline.atmds_noise`), and every slider has its end stop at the
    shortest ``stroke_m`` of the ATMDs' limits. ``saturate``: each motor's force limit (N, one per
    ATMD) at which the plant clips the whole force in every controlled case
    (:func:`pcatmd_sim.plant.offline.simulate`); the motor force is then computed from the force
    applied, the commanded force stays ``force``."""
    atmds = specimen.system.atmds
    noise = atmds_noise(gm.accel.size, len(atmds), noise_std, noise_seed)
    strokes = [lim.stroke_m for lim in specimen.atmd_limits if lim.stroke_m is not None]
    res = simulate_all(specimen, gm, gains, lqr_gain, noise, interlock=interlock_settings(
        specimen, force_limit, interlock), end_stop_m=min(strokes) if strokes else None, saturate=saturate)
    res = {case: replace(r, motor_force=np.zeros_like(r.force) if case == "uncontrolled" else np.column_stack(
               [motor_force(r.stroke[:, i], r.rel_velocity[:, i],
                            (r.force if r.applied_force is None else r.applied_force)[:, i], a, "force")
                for i, a in enumerate(atmds)]))
           for case, r in res.items()}
    floor = reference_floor(noise_std if noise_seed is not None else None)
    return res, record_metrics(res, building_weight(specimen), floor, specimen.names, atmds)


#: Per-floor histories of a :class:`pcatmd_sim.plant.offline.Response` that a record job does not
#: send back: its metrics (computed in the job) summarise them, and the command uses only the
#: roof, stroke, force, floor displacement and acceleration histories afterwards (failures, the
#: interlock lines, the modal view, the plots' floor profile).
FLOOR_HISTORIES = ("floor_vel", "drift")


def simulate_record_job(job: tuple) -> tuple[dict, dict]:
    """:func:`simulate_record` of one ``(specimen, record, gains, K, noise seed, noise std, force
    limit, interlock on, saturation limits or None)`` (a job of
    :func:`pcatmd_sim.plant.workers.process_map`), without the :data:`FLOOR_HISTORIES` (None):
    on the 30-storey frame each is 10 of a record's 43 MB, pickled through a worker's pipe."""
    res, metrics = simulate_record(*job)
    return {case: replace(r, **dict.fromkeys(FLOOR_HISTORIES)) for case, r in res.items()}, metrics


def interlock_settings(specimen: Specimen, force_limit: float | None = None, trips: bool = True
                       ) -> tuple[InterlockSettings, ...]:
    """Each ATMD's interlock (what its phase_controller_node runs by default): the motor force
    clamp at ``force_limit`` (N; None = the specimen's ``motor_force_n``, inf = none) and, with
    ``trips``, the stroke interlock and divergence detector; ``trips`` False keeps the clamp only
    (``--no-interlock``)."""
    out = tuple(InterlockSettings.for_atmd(a, lim, force_limit)
                for a, lim in zip(specimen.system.atmds, specimen.atmd_limits, strict=True))
    if trips:
        return out
    return tuple(replace(s, stroke_trip_m=math.inf, command_bound_n=math.inf, accel_bound_m_s2=math.inf)
                 for s in out)


def record_failures(gm: Any, res: dict, specimen: Specimen) -> list[str]:
    """:func:`pcatmd_sim.plant.failures.run_failures` of the cases a lab runs (passive, pca_atmd)
    of one record; the LQR case is a reference design no node runs (its peaks stay in the table,
    marked when beyond the limits)."""
    out = []
    for case, r in res.items():
        if case not in ("passive", "pca_atmd"):
            continue
        out += run_failures(f"{gm.name} {case}", r.t, r.stroke, r.motor_force, specimen.limits,
                            interlock_trips(r.interlock), end_stop_impacts(r.end_stop, r.dt),
                            signals=(r.roof_abs_accel,), rel_velocity=r.rel_velocity)
    return out


def _num(x: Any) -> float | None:
    return None if x is None else float(x)


def record_json(gm: Any, metrics: dict[str, CaseMetrics], extra: dict,
                assessment: Assessment | None = None, paper: bool = True) -> dict:
    """The JSON object of one record (SI units); a case that did not run is null; ``paper_table5``
    is null unless the specimen is the paper's (``paper``,
    :func:`pcatmd_control.config.specimen.is_paper_specimen`)."""
    obj: dict[str, Any] = {
        "record": gm.name,
        "pga_gal": float(gm.pga_gal),
        "substitute_for": gm.substitute_for,
    }
    for case in CASES:
        m = metrics.get(case)
        if m is None:
            obj[case] = None
            continue
        obj[case] = {k: _num(getattr(m, k)) for k in CASE_KEYS}
        obj[case]["criteria"] = {k: _num(v) for k, v in m.criteria.items()}
    row = paper_row(gm.name) if paper else None
    obj["paper_table5"] = None if row is None else {
        "uncontrolled_peak_abs_accel": row.uncontrolled_peak, "pca_atmd_peak_abs_accel": row.pca_peak,
        "peak_stroke_m": row.stroke_cm / 100.0, "RL1_pct": row.RL1_pct, "RL2_pct": row.RL2_pct,
    }
    obj["force_definitions"] = FORCE_DOC
    if assessment is not None:
        obj.update(assessment.json())
    obj.update(extra)
    return obj


# --- table --------------------------------------------------------------------------------
def _fmt(x: float | None, spec: str) -> str:
    width = spec.lstrip("<>^").split(".")[0]
    return format("—", f">{width}") if x is None else format(x, spec)


def _flagged(case: str, quantity: str, assessment: Assessment | None) -> bool:
    return assessment is not None and any(v["case"] == case and v["quantity"] == quantity
                                          for v in assessment.violations)


def _mark(text: str, flag: bool) -> str:
    return (text + "!") if flag else (text + " ")


def format_table(rows: list[tuple[Any, dict[str, CaseMetrics]]],
                 assessments: list[Assessment | None] | None = None, source: str = "offline simulation",
                 paper: bool = True) -> str:
    """Table 5's layout (ours beside the paper's), then every case that ran, with both forces.
    ``paper`` False (another specimen than the paper's): the paper's columns are ``—``."""
    assessments = assessments if assessments is not None else [None] * len(rows)
    theirs = ("paper Table 5 (experiment)" if paper else
              "paper Table 5: — (measured on the paper's 3-storey specimen, not this one)")
    lines = [
        f"Roof absolute acceleration: ours ({source}) | {theirs}",
        f"{'record':<13}{'PGA':>6} | {'w/o ctrl':>8} {'PCA peak':>8} {'stroke':>7}  {'RL1':>6} {'RL2':>6} |"
        f" {'w/o ctrl':>8} {'PCA peak':>8} {'stroke':>7} {'RL1':>6} {'RL2':>6}",
        f"{'':<13}{'gal':>6} | {'m/s²':>8} {'m/s²':>8} {'cm':>7}  {'%':>6} {'%':>6} |"
        f" {'m/s²':>8} {'m/s²':>8} {'cm':>7} {'%':>6} {'%':>6}",
    ]
    rl1s, rl2s, notes, missing_rl = [], [], [], []
    for (gm, m), a in zip(rows, assessments, strict=True):
        unc, pca = m["uncontrolled"], m.get("pca_atmd")
        p = paper_row(gm.name) if paper else None
        mark = "*" if gm.substitute_for else ""
        if gm.substitute_for:
            notes.append(f"  * {gm.name}: substitute for {gm.substitute_for}")
        if pca is None:
            ran = ", ".join(c for c in m if c != "uncontrolled") or "none"
            notes.append(f"  {gm.name}: no pca_atmd run (ran: {ran}; see the table of every case)")
        elif pca.RL1_pct is not None:
            rl1s.append(pca.RL1_pct)
            rl2s.append(pca.RL2_pct)
        else:
            missing_rl.append(gm.name)
        stroke = None if pca is None else pca.peak_stroke_m * 100
        lines.append(
            f"{gm.name + mark:<13}{gm.pga_gal:>6.1f} | {unc.peak_abs_accel:>8.3f} "
            f"{_fmt(None if pca is None else pca.peak_abs_accel, '>8.3f')} "
            f"{_mark(_fmt(stroke, '>7.2f'), _flagged('pca_atmd', 'stroke', a))} "
            f"{_fmt(None if pca is None else pca.RL1_pct, '>6.1f')} "
            f"{_fmt(None if pca is None else pca.RL2_pct, '>6.1f')} |"
            f" {_fmt(p and p.uncontrolled_peak, '>8.3f')} {_fmt(p and p.pca_peak, '>8.3f')}"
            f" {_fmt(p and p.stroke_cm, '>7.2f')} {_fmt(p and p.RL1_pct, '>6.1f')}"
            f" {_fmt(p and p.RL2_pct, '>6.1f')}"
        )
    if len(rows) > 1 and rl1s:
        over = "" if len(rl1s) == len(rows) else f" ({len(rl1s)} of {len(rows)})"
        lines.append(
            f"{'average' + over:<19} | {'':>8} {'':>8} {'':>7}  {np.mean(rl1s):>6.1f} {np.mean(rl2s):>6.1f} |"
            f" {'':>8} {'':>8} {'':>7} {_fmt(TABLE5_AVERAGE_RL1_PCT if paper else None, '>6.1f')}"
            f" {_fmt(TABLE5_AVERAGE_RL2_PCT if paper else None, '>6.1f')}"
        )
    if missing_rl:
        notes.append(f"  RL not computed for {', '.join(missing_rl)} (essentially no uncontrolled response; "
                     "see the warnings)")
    lines.append("")
    lines.append("Every case that ran (ours; RL against the same uncontrolled run): peak and rms of the roof "
                 "absolute acceleration; u cmd = commanded force, motor = force the motor delivers")
    lines.append(
        f"{'record':<13}{'case':<13}{'peak':>7} {'rms':>7} {'RL1':>6} {'RL2':>6} {'stroke':>7}  "
        f"{'u cmd':>7} {'motor':>7}  {'drift':>7} {'J1':>5} {'J2':>5} {'J4':>6}"
    )
    lines.append(
        f"{'':<13}{'':<13}{'m/s²':>7} {'m/s²':>7} {'%':>6} {'%':>6} {'cm':>7}  {'N':>7} {'N':>7}  {'mm':>7}"
    )
    flagged = False
    for (gm, m), a in zip(rows, assessments, strict=True):
        for case in ("uncontrolled", "passive", "pca_atmd", "lqr"):
            if case not in m:
                continue
            c = m[case]
            fs, ff = _flagged(case, "stroke", a), _flagged(case, "motor_force", a)
            # Velocity and power have no column: the row ends in "!" (the warning line says which).
            fo = _flagged(case, "velocity", a) or _flagged(case, "motor_power", a)
            flagged = flagged or fs or ff or fo
            lines.append(
                f"{gm.name:<13}{case:<13}{c.peak_abs_accel:>7.3f} {c.rms_abs_accel:>7.3f} "
                f"{_fmt(c.RL1_pct, '>6.1f')} {_fmt(c.RL2_pct, '>6.1f')} "
                f"{_mark(_fmt(c.peak_stroke_m * 100, '>7.2f'), fs)} {_fmt(c.peak_command_force_N, '>7.1f')} "
                f"{_mark(_fmt(c.peak_motor_force_N, '>7.1f'), ff)} {c.peak_drift_m * 1000:>7.2f} "
                f"{_fmt(c.criteria['J1'], '>5.2f')} {_fmt(c.criteria['J2'], '>5.2f')} "
                f"{_fmt(c.criteria['J4'], '>6.3f')}" + (" !" if fo else "")
            )
    lines.append(f"  J1 = {CRITERIA_DOC['J1']}; J2 = {CRITERIA_DOC['J2']}; J4 = {CRITERIA_DOC['J4']}; "
                 "drift = peak inter-storey drift")
    warn_lines = []
    for (gm, _), a in zip(rows, assessments, strict=True):
        if a is not None:
            warn_lines += [f"  warning ({gm.name}): {line}" for line in a.lines()]
    if flagged:
        notes.append("  ! beyond the specimen's limits (specimen.atmd.limits in the config)")
    return "\n".join(lines + (["", *notes] if notes else []) + warn_lines)


# --- the per-floor view: every floor, every ATMD ---------------------------------------------
#: Keys of a case object that the one-ATMD JSON has too (same meaning at the roof).
def per_floor_record_metrics(responses: Mapping[str, Response], weight_N: float,
                             names: Sequence[str] | None = None, atmds: Sequence[Any] | None = None,
                             reference_floor: float = 0.0) -> dict[str, dict[str, Any]]:
    """The per-floor JSON object (:meth:`CaseMetrics.per_floor`) of every case of
    :func:`pcatmd_sim.plant.metrics.record_metrics` (``responses`` must hold ``uncontrolled``)."""
    return {c: cm.per_floor() for c, cm in record_metrics(responses, weight_N, reference_floor, names,
                                                          atmds).items()}


def averages(records: Sequence[Mapping[str, Any]], cases: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per case, the mean over ``records`` (record JSON objects) of the roof's and the worst
    floor's RL1/RL2 and the largest peak stroke and force over the records."""
    out = {}
    for case in cases:
        objs = [r[case] for r in records if r.get(case) and r[case]["RL1_pct"] is not None]
        if not objs:  # no record with a usable reference (or no such case)
            continue
        out[case] = {
            "RL1_pct": float(np.mean([o["RL1_pct"] for o in objs])),
            "RL2_pct": float(np.mean([o["RL2_pct"] for o in objs])),
            "worst_floor_RL1_pct": float(np.mean([o["worst_floor"]["RL1_pct"] for o in objs])),
            "worst_floor_RL2_pct": float(np.mean([o["worst_floor"]["RL2_pct"] for o in objs])),
            "max_peak_stroke_m": float(np.max([o["peak_stroke_m"] for o in objs])),
            "max_peak_force_N": float(np.max([o["peak_command_force_N"] for o in objs])),
        }
    return out


def _f(x: float | int | None, spec: str) -> str:
    """``x`` formatted, or a dash of the same width when it is not given (no usable reference)."""
    if x is None:
        return "—".rjust(int(spec.lstrip(">").split(".")[0].rstrip("fd")))
    return format(x, spec)


def _kn(x: float | None, spec: str = ".4g") -> str:
    """A force (N) in kN, or a dash when the run does not give it (a bag without the topic)."""
    if x is None:
        return "—".rjust(int(spec.lstrip(">").split(".")[0] or 0))
    return format(x / 1e3, spec)


def format_per_floor_table(records: Sequence[Mapping[str, Any]], cases: Sequence[str]) -> str:
    """Text table: per record and case the roof's and the worst floor's RL1/RL2, the largest
    stroke and force, then the averages over the records and every ATMD's figures."""
    head = (f"{'record':<13}{'case':<13}{'roof pk':>8} {'RL1':>6} {'RL2':>6} | {'worst RL1':>9} "
            f"{'(fl)':>4} {'worst RL2':>9} {'(fl)':>4} | {'stroke':>7} {'u cmd':>9} {'drift':>6}")
    unit = (f"{'':<13}{'':<13}{'m/s²':>8} {'%':>6} {'%':>6} | {'%':>9} {'':>4} {'%':>9} {'':>4} | "
            f"{'cm':>7} {'kN':>9} {'mm':>6}")
    lines = ["Roof and worst floor (smallest reduction) absolute acceleration; largest ATMD stroke and "
             "commanded force (u cmd; motor force per ATMD below); drift: largest inter-storey drift",
             head, unit]
    flagged = False
    for r in records:
        for case in cases:
            c = r.get(case)
            if not c:
                continue
            over = sorted({v["quantity"] for v in r.get("limit_violations") or () if v["case"] == case})
            flagged = flagged or bool(over)
            w = c["worst_floor"] or {"RL1_pct": None, "RL1_floor": None, "RL2_pct": None, "RL2_floor": None}
            lines.append(
                f"{r['record']:<13}{case:<13}{c['peak_abs_accel']:>8.3f} {_f(c['RL1_pct'], '>6.1f')} "
                f"{_f(c['RL2_pct'], '>6.1f')} | {_f(w['RL1_pct'], '>9.1f')} {_f(w['RL1_floor'], '>4d')} "
                f"{_f(w['RL2_pct'], '>9.1f')} {_f(w['RL2_floor'], '>4d')} | "
                f"{c['peak_stroke_m'] * 100:>7.2f} {_kn(c['peak_command_force_N'], '>9.4g')} "
                f"{c['peak_drift_m'] * 1000:>6.2f}" + (f" ! {', '.join(over)}" if over else ""))
    if flagged:
        lines.append("  ! beyond an ATMD's limits (specimen.atmd.limits / specimen.atmds.<name>.limits): "
                     "the quantities named; the warning lines name the ATMD")
    avg = averages(records, cases)
    if len(records) > 1:
        lines += ["", f"average over {len(records)} records",
                  f"{'case':<13}{'RL1':>6} {'RL2':>6} | {'worst RL1':>9} {'worst RL2':>9} | "
                  f"{'max stroke':>10} {'max u cmd':>10}",
                  f"{'':<13}{'%':>6} {'%':>6} | {'%':>9} {'%':>9} | {'cm':>10} {'kN':>10}"]
        for case, a in avg.items():
            lines.append(f"{case:<13}{a['RL1_pct']:>6.1f} {a['RL2_pct']:>6.1f} | "
                         f"{a['worst_floor_RL1_pct']:>9.1f} {a['worst_floor_RL2_pct']:>9.1f} | "
                         f"{a['max_peak_stroke_m'] * 100:>10.2f} {a['max_peak_force_N'] / 1e3:>10.4g}")
    lines += ["", "per ATMD (peak stroke cm / peak u cmd kN / RMS u cmd kN / peak motor force kN)"]
    for r in records:
        for case in ("passive", "pca_atmd", "lqr"):
            c = r.get(case)
            if not c:
                continue
            # kN to 4 significant digits: the paper specimen's 30 N is 0.0302, not 0.03
            parts = [f"{a['name']}: {a['peak_stroke_m'] * 100:.2f} / {_kn(a['peak_force_N'])} / "
                     f"{_kn(a['rms_force_N'])} / {_kn(a['peak_motor_force_N'])}"
                     for a in c["atmds"]]
            lines.append(f"{r['record']:<13}{case:<13}" + "; ".join(parts))
    return "\n".join(lines)


def per_atmd_limit_check(obj: Mapping[str, Any], limits: Sequence[Any] | None, list_form: bool
                         ) -> tuple[list[dict[str, Any]], list[str]]:
    """(violations, warning lines) of every ATMD's peak stroke (m), motor force (N), velocity (m/s)
    and motor power (W) in one record's per-floor object against that ATMD's limits (``limits[i]``,
    :attr:`pcatmd_control.config.specimen.Specimen.atmd_limits`: ``specimen.atmd.limits`` or
    ``specimen.atmds.<name>.limits``; None = not known)."""
    from pcatmd_sim.plant.failures import limit_key
    from pcatmd_sim.plant.metrics import CLAMP_TOL, NO_LIMITS, NO_LIMITS_MULTI

    if limits is None or all(limits_missing(x) for x in limits):
        return [], [NO_LIMITS_MULTI if list_form else NO_LIMITS]
    out: list[dict[str, Any]] = []
    lines: list[str] = []
    for case in ("passive", "pca_atmd", "lqr"):
        for i, a in enumerate((obj.get(case) or {}).get("atmds", [])):
            lim = limits[i]
            checks = (("stroke", a["peak_stroke_m"], lim.stroke_m, "m", 100, "cm", "stroke_m"),
                      ("motor_force", a["peak_motor_force_N"], lim.motor_force_n, "N", 1, "N",
                       "motor_force_n"),
                      ("velocity", a.get("peak_rel_velocity_m_s"), lim.velocity_m_s, "m/s", 1, "m/s",
                       "velocity_m_s"),
                      ("motor_power", a.get("peak_motor_power_W"), lim.power_w, "W", 1, "W", "power_w"))
            for quantity, value, limit, unit, scale, shown, key in checks:
                tol = CLAMP_TOL.get(quantity, 0.0)
                if value is not None and limit is not None and value > limit * (1 + tol):
                    out.append({"case": case, "atmd": a["name"], "quantity": quantity, "peak": float(value),
                                "limit": float(limit), "unit": unit})
                    where = limit_key(a["name"] if list_form else None, key)
                    lines.append(f"{case} ({a['name']}): peak {quantity.replace('_', ' ')} "
                                 f"{value * scale:.4g} {shown} exceeds the specimen's limit "
                                 f"{limit * scale:.4g} {shown} ({where})")
    return out, lines
