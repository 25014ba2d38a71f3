"""Metrics of a run with m ATMDs: every floor, every ATMD, the roof and the worst floor.

Per case, against the uncontrolled run of the same record (every slider locked):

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

Pure; SI units.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pcatmd_control.errors import PcatmdError

from pcatmd_sim.plant.metrics import motor_force, peak, rl1, rl2, rms
from pcatmd_sim.plant.multi_offline import MultiResponse
from pcatmd_sim.plant.table5 import CASE_KEYS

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


def multi_case_metrics(resp: MultiResponse, unc: MultiResponse, weight_N: float,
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


def multi_record_metrics(responses: Mapping[str, MultiResponse], weight_N: float,
                         names: Sequence[str] | None = None, atmds: Sequence[Any] | None = None,
                         reference_floor: float = 0.0) -> dict[str, dict[str, Any]]:
    """:func:`multi_case_metrics` of every case (``responses`` must hold ``uncontrolled``)."""
    if "uncontrolled" not in responses:
        raise PcatmdError("responses: the uncontrolled case is needed as the reference")
    unc = responses["uncontrolled"]
    return {c: multi_case_metrics(r, unc, weight_N, names, atmds, reference_floor)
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


def format_multi_table(records: Sequence[Mapping[str, Any]], cases: Sequence[str]) -> str:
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
