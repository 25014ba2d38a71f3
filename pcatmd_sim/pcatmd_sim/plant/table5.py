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
from pcatmd_control.errors import PcatmdError
from pcatmd_control.law.interlock import InterlockSettings
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.failures import end_stop_impacts, interlock_trips, run_failures
from pcatmd_sim.plant.metrics import (
    CRITERIA_DOC,
    NO_LIMITS,
    CaseMetrics,
    building_weight,
    comparison_warnings,
    limit_violations,
    limits_missing,
    motor_force,
    peak,
    record_metrics,
    reference_floor,
    rl1,
    rl2,
    rms,
    violation_text,
)
from pcatmd_sim.plant.offline import CASES, AtmdsResponse, simulate_all
from pcatmd_sim.plant.paper_results import TABLE5_AVERAGE_RL1_PCT, TABLE5_AVERAGE_RL2_PCT, paper_row
from pcatmd_sim.plant.sensor_noise import accelerometer_noise

CASE_KEYS = ("peak_abs_accel", "rms_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m",
             "peak_command_force_N", "peak_motor_force_N", "peak_drift_m")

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
    gains: PhaseGains,
    lqr_gain: np.ndarray,
    noise_seed: int | None,
    noise_std: float,
    force_limit: float | None = None,
    interlock: bool = True,
) -> tuple[dict, dict[str, CaseMetrics]]:
    """(responses by case, metrics by case) for one loaded record. The offline actuator is an
    ideal force actuator: the motor force is u plus the virtual spring and damper.

    The PCA-ATMD runs with the interlock the phase_controller_node runs
    (:func:`interlock_settings`: the motor force clamp at ``force_limit`` N, None = the specimen's
    ``motor_force_n``, ``inf`` = none; with ``interlock`` the stroke interlock and the divergence
    detector too), and every slider has its end stop at the specimen's ``stroke_m``."""
    noise = accelerometer_noise(gm.accel.size, noise_std, noise_seed)
    res = simulate_all(specimen, gm, gains, lqr_gain, noise, interlock=interlock_settings(
        specimen, force_limit, interlock), end_stop_m=specimen.limits.stroke_m)
    res = {case: replace(r, motor_force=np.zeros_like(r.force) if case == "uncontrolled" else
                         motor_force(r.stroke, r.rel_velocity, r.force, specimen.atmd, "force"))
           for case, r in res.items()}
    floor = reference_floor(noise_std if noise_seed is not None else None)
    return res, record_metrics(res, building_weight(specimen), floor)


def interlock_settings(specimen: Specimen, force_limit: float | None = None, trips: bool = True
                       ) -> InterlockSettings:
    """The interlock of the specimen's ATMD (what phase_controller_node runs by default): the motor
    force clamp at ``force_limit`` (N; None = the specimen's ``motor_force_n``, inf = none) and,
    with ``trips``, the stroke interlock and divergence detector; ``trips`` False keeps the clamp
    only (``--no-interlock``)."""
    s = InterlockSettings.for_atmd(specimen.atmd, specimen.limits, force_limit)
    if trips:
        return s
    return replace(s, stroke_trip_m=math.inf, command_bound_n=math.inf, accel_bound_m_s2=math.inf)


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
                            signals=(r.roof_abs_accel,))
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
            flagged = flagged or fs or ff
            lines.append(
                f"{gm.name:<13}{case:<13}{c.peak_abs_accel:>7.3f} {c.rms_abs_accel:>7.3f} "
                f"{_fmt(c.RL1_pct, '>6.1f')} {_fmt(c.RL2_pct, '>6.1f')} "
                f"{_mark(_fmt(c.peak_stroke_m * 100, '>7.2f'), fs)} {_fmt(c.peak_command_force_N, '>7.1f')} "
                f"{_mark(_fmt(c.peak_motor_force_N, '>7.1f'), ff)} {c.peak_drift_m * 1000:>7.2f} "
                f"{_fmt(c.criteria['J1'], '>5.2f')} {_fmt(c.criteria['J2'], '>5.2f')} "
                f"{_fmt(c.criteria['J4'], '>6.3f')}"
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
ROOF_KEYS = CASE_KEYS


def _col_rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(x) ** 2, axis=0))


def _col_peak(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(np.asarray(x)), axis=0)


def _ratio(a: float, b: float, what: str) -> float:
    if b == 0.0:
        raise PcatmdError(f"{what}: the uncontrolled response is identically zero, nothing to normalise by")
    return a / b


def per_floor_case_metrics(resp: AtmdsResponse, unc: AtmdsResponse, weight_N: float,
                       names: Sequence[str] | None = None, atmds: Sequence[Any] | None = None,
                       reference_floor: float = 0.0) -> dict[str, Any]:
    """The JSON object of one case (module docstring). ``atmds``: the specimen's ATMDs (kd, cd for
    the motor force; None: the motor force is not given)."""
    if not (np.isfinite(weight_N) and weight_N > 0):
        raise PcatmdError(f"weight_N: must be > 0 N, got {weight_N}")
    for name in ("floor_abs_accel", "drift", "stroke", "force", "floor_disp"):
        for r in (resp, unc):
            a = getattr(r, name)
            if not np.all(np.isfinite(a)):
                raise PcatmdError(f"{r.case}.{name}: contains NaN or infinite values")
    N = resp.floor_abs_accel.shape[1]
    m = len(resp.floors)
    names = list(names) if names is not None else [f"floor{f}" for f in resp.floors]
    floors = []
    for j in range(N):
        acc, acc_u = resp.floor_abs_accel[:, j], unc.floor_abs_accel[:, j]
        floors.append({
            "floor": j + 1,
            "peak_abs_accel": peak(acc), "rms_abs_accel": rms(acc),
            "peak_drift_m": peak(resp.drift[:, j]), "rms_drift_m": rms(resp.drift[:, j]),
            "RL1_pct": rl1(acc, acc_u), "RL2_pct": rl2(acc, acc_u),
        })
    motor = [None] * m
    if atmds is not None:
        motor = [np.zeros(resp.force.shape[0]) if resp.case == "uncontrolled" else
                 motor_force(resp.stroke[:, i], resp.rel_velocity[:, i], resp.force[:, i], atmds[i], "force")
                 for i in range(m)]
    per_atmd = [{
        "name": names[i], "floor": int(resp.floors[i]),
        "peak_stroke_m": peak(resp.stroke[:, i]), "rms_stroke_m": rms(resp.stroke[:, i]),
        "peak_force_N": peak(resp.force[:, i]), "rms_force_N": rms(resp.force[:, i]),
        "peak_motor_force_N": None if motor[i] is None else peak(motor[i]),
        "rms_motor_force_N": None if motor[i] is None else rms(motor[i]),
        "saturated_samples": int(resp.saturated_samples[i]) if resp.saturated_samples else 0,
    } for i in range(m)]
    ok = peak(unc.roof_abs_accel) > reference_floor
    if not ok:  # an essentially zero reference says nothing (pcatmd_sim.plant.metrics)
        for f in floors:
            f["RL1_pct"] = f["RL2_pct"] = None
    w1 = min(floors, key=lambda f: (f["RL1_pct"], -f["floor"])) if ok else None
    w2 = min(floors, key=lambda f: (f["RL2_pct"], -f["floor"])) if ok else None
    roof_unc = unc.floor_disp[:, -1]
    stroke_pk, stroke_rms = _col_peak(resp.stroke), _col_rms(resp.stroke)
    force_pk, force_rms = _col_peak(resp.force), _col_rms(resp.force)
    crit = {
        "J1": _ratio(peak(resp.drift), peak(unc.drift), "uncontrolled drift"),
        "J2": _ratio(peak(resp.floor_abs_accel), peak(unc.floor_abs_accel), "uncontrolled acceleration"),
        "J3": _ratio(float(np.max(stroke_pk)), peak(roof_unc), "uncontrolled roof displacement"),
        "J4": float(np.max(force_pk)) / weight_N,
        "J6": _ratio(float(np.max(_col_rms(resp.drift))), float(np.max(_col_rms(unc.drift))),
                     "uncontrolled drift"),
        "J7": _ratio(float(np.max(_col_rms(resp.floor_abs_accel))),
                     float(np.max(_col_rms(unc.floor_abs_accel))), "uncontrolled acceleration"),
        "J8": _ratio(float(np.max(stroke_rms)), rms(roof_unc), "uncontrolled roof displacement"),
        "J9": float(np.max(force_rms)) / weight_N,
    }
    motor_pk = None if motor[0] is None else max(peak(f) for f in motor)
    return {
        "peak_abs_accel": peak(resp.roof_abs_accel),
        "rms_abs_accel": rms(resp.roof_abs_accel),
        "RL1_pct": rl1(resp.roof_abs_accel, unc.roof_abs_accel) if ok else None,
        "RL2_pct": rl2(resp.roof_abs_accel, unc.roof_abs_accel) if ok else None,
        "peak_stroke_m": float(np.max(stroke_pk)),
        "peak_command_force_N": float(np.max(force_pk)),
        "peak_motor_force_N": motor_pk,
        "peak_drift_m": peak(resp.drift),
        "worst_floor": None if not ok else {"RL1_pct": w1["RL1_pct"], "RL1_floor": w1["floor"],
                                            "RL2_pct": w2["RL2_pct"], "RL2_floor": w2["floor"]},
        "floors": floors,
        "atmds": per_atmd,
        "criteria": crit,
    }


def per_floor_record_metrics(responses: Mapping[str, AtmdsResponse], weight_N: float,
                         names: Sequence[str] | None = None, atmds: Sequence[Any] | None = None,
                         reference_floor: float = 0.0) -> dict[str, dict[str, Any]]:
    """:func:`per_floor_case_metrics` of every case (``responses`` must hold ``uncontrolled``)."""
    if "uncontrolled" not in responses:
        raise PcatmdError("responses: the uncontrolled case is needed as the reference")
    unc = responses["uncontrolled"]
    return {c: per_floor_case_metrics(r, unc, weight_N, names, atmds, reference_floor)
            for c, r in responses.items()}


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
    for r in records:
        for case in cases:
            c = r.get(case)
            if not c:
                continue
            w = c["worst_floor"] or {"RL1_pct": None, "RL1_floor": None, "RL2_pct": None, "RL2_floor": None}
            lines.append(
                f"{r['record']:<13}{case:<13}{c['peak_abs_accel']:>8.3f} {_f(c['RL1_pct'], '>6.1f')} "
                f"{_f(c['RL2_pct'], '>6.1f')} | {_f(w['RL1_pct'], '>9.1f')} {_f(w['RL1_floor'], '>4d')} "
                f"{_f(w['RL2_pct'], '>9.1f')} {_f(w['RL2_floor'], '>4d')} | "
                f"{c['peak_stroke_m'] * 100:>7.2f} {c['peak_command_force_N'] / 1e3:>9.4g} "
                f"{c['peak_drift_m'] * 1000:>6.2f}")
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
            parts = [f"{a['name']}: {a['peak_stroke_m'] * 100:.2f} / {a['peak_force_N'] / 1e3:.4g} / "
                     f"{a['rms_force_N'] / 1e3:.4g} / {a['peak_motor_force_N'] / 1e3:.4g}"
                     for a in c["atmds"]]
            lines.append(f"{r['record']:<13}{case:<13}" + "; ".join(parts))
    return "\n".join(lines)


def simulate_record_job(job: tuple) -> tuple[dict, dict]:
    """:func:`pcatmd_sim.plant.table5.simulate_record` of one ``(specimen, record, gains, K,
    noise seed, noise std, force limit, interlock on)`` (a job of
    :func:`pcatmd_sim.plant.workers.process_map`)."""
    return simulate_record(*job)
