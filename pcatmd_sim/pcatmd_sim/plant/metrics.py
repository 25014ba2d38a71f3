"""Evaluation metrics of a controlled run against the uncontrolled one.

The paper's two reduction ratios on the roof's absolute acceleration ``ẍ3t = ẍ3 + ẍg``:

* Eq. 19: ``RL1 = (1 - max|ẍ3t|_ctrl / max|ẍ3t|_unc) · 100 %`` (peak, "L1" in the paper's naming),
* Eq. 20: ``RL2 = (1 - ‖ẍ3t‖₂_ctrl / ‖ẍ3t‖₂_unc) · 100 %`` (L2 norm over the same samples, so the
  ratio is also the RMS ratio).

Plus normalised peak and RMS criteria in the style of the ASCE active-mass-driver benchmark
(Spencer, Dyke & Deoskar 1998, Earthq. Eng. Struct. Dyn. 27): each response of the controlled
structure divided by the matching response of the *uncontrolled* one (slider locked), and the
control force divided by the building's weight. Only those that apply to a 3-storey frame with a
roof ATMD and an acceleration/velocity sensor pair are kept (``J5``/``J10``-type actuator
velocity/acceleration criteria are left out: the slider's own acceleration is not a design
quantity here). Definitions (h_i cancels because the specimen's storeys share one height):

====  =====================================================================================
J1    max_{t,i} |d_i| / max_{t,i} |d_i,unc|          peak inter-storey drift (ratio)
J2    max_{t,i} |ẍa_i| / max_{t,i} |ẍa_i,unc|        peak absolute floor acceleration
J3    max_t |stroke| / max_t |x_N,unc|               peak stroke / uncontrolled peak roof disp.
J4    max_t |u| / W                                  peak force / building weight
J6    max_i rms(d_i) / max_i rms(d_i,unc)            RMS drift
J7    max_i rms(ẍa_i) / max_i rms(ẍa_i,unc)          RMS absolute floor acceleration
J8    rms(stroke) / rms(x_N,unc)                     RMS stroke / uncontrolled RMS roof disp.
J9    rms(u) / W                                     RMS force / building weight
====  =====================================================================================

W = g·(Σ floor masses + Σ slider masses md) (N); the inertial mass mi is rotating inertia, not
weight. J4/J9 use the *commanded* control force u (Eq. 12), the benchmark's control force.

Two forces, each under its own name everywhere (tables, JSON, ``analyze``):

* ``command_force`` -- u[k], the phase-control (or LQR) force the controller commands (Eq. 12);
* ``motor_force`` -- what the motor actually delivers to the slider: the force the plant applied
  (after the passive fallback and saturation, plus friction when it is on) and, where the model
  carries them as physical elements (force mode), the virtual spring kd·stroke and damper
  cd·v_rel that the motor makes on the real specimen (Sec. 4.2). In servo-velocity mode the motor
  loop's force already holds all of it. This is the force the specimen's motor limit bounds.

A reduction ratio against an uncontrolled response that is essentially zero says nothing: RL1,
RL2 and the ratio criteria are None when the uncontrolled peak roof acceleration is below
``reference_floor`` (:func:`reference_floor`: the accelerometer's noise band, at least
:data:`MIN_REFERENCE_ACCEL`).

The benchmark takes the worst (largest) value over its earthquakes; per-record values are given
here and ``worst_over_records`` forms that maximum.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pcatmd_control.errors import PcatmdError

from pcatmd_sim.plant.offline import Response

G = 9.80665  # m/s², standard gravity

#: Below this uncontrolled peak roof acceleration (m/s², 0.1 gal) there is no response to reduce:
#: a thousandth of the paper's weakest uncontrolled peak (2.358 m/s², Table 5) and far below the
#: ±0.1 m/s² noise of its accelerometers (Sec. 4.4).
MIN_REFERENCE_ACCEL = 1e-3

#: RL and the ratio criteria are against the uncontrolled run; J4 and J9 are against the weight.
RATIO_CRITERIA = ("J1", "J2", "J3", "J6", "J7", "J8")

CRITERIA_DOC = {
    "J1": "peak inter-storey drift / uncontrolled peak drift",
    "J2": "peak absolute floor acceleration / uncontrolled peak",
    "J3": "peak ATMD stroke / uncontrolled peak roof displacement",
    "J4": "peak commanded control force u / building weight W",
    "J6": "RMS inter-storey drift / uncontrolled RMS drift",
    "J7": "RMS absolute floor acceleration / uncontrolled RMS",
    "J8": "RMS ATMD stroke / uncontrolled RMS roof displacement",
    "J9": "RMS commanded control force u / building weight W",
}


def _finite(name: str, x: np.ndarray) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.size == 0:
        raise PcatmdError(f"{name}: empty signal")
    if not np.all(np.isfinite(arr)):
        raise PcatmdError(f"{name}: contains NaN or infinite values")
    return arr


def _nonzero(name: str, value: float) -> float:
    if value == 0.0:
        raise PcatmdError(f"{name}: the uncontrolled response is identically zero, nothing to normalise by")
    return value


def peak(x: np.ndarray) -> float:
    """max |x| over all samples (and columns)."""
    return float(np.max(np.abs(_finite("signal", x))))


def rms(x: np.ndarray) -> float:
    """Root mean square over time of a 1-D signal."""
    a = _finite("signal", x)
    return float(np.sqrt(np.mean(a**2)))


def rl1(controlled: np.ndarray, uncontrolled: np.ndarray) -> float:
    """Eq. 19: peak reduction (%) of the roof's absolute acceleration."""
    c = _finite("controlled", controlled)
    u = _finite("uncontrolled", uncontrolled)
    return (1.0 - float(np.max(np.abs(c))) / _nonzero("uncontrolled", float(np.max(np.abs(u))))) * 100.0


def rl2(controlled: np.ndarray, uncontrolled: np.ndarray) -> float:
    """Eq. 20: L2-norm reduction (%) of the roof's absolute acceleration (same sample count)."""
    c = _finite("controlled", controlled)
    u = _finite("uncontrolled", uncontrolled)
    if c.shape != u.shape:
        raise PcatmdError(
            f"the controlled run has {c.shape[0]} samples and the uncontrolled {u.shape[0]}: RL2 compares "
            "the same record sample by sample (same record, duration and sample time)"
        )
    return (1.0 - float(np.linalg.norm(c)) / _nonzero("uncontrolled", float(np.linalg.norm(u)))) * 100.0


def building_weight(specimen: object) -> float:
    """W = g·(Σ floor masses + Σ md) (N) of a :class:`pcatmd_control.config.specimen.Specimen`."""
    system = specimen.system  # type: ignore[attr-defined]
    mass = sum(system.building.floor_masses) + sum(a.slider_mass for a in system.atmds)
    return G * float(mass)


def reference_floor(noise_std: float | None = None) -> float:
    """The uncontrolled peak roof acceleration (m/s²) below which RL is not computed: the
    accelerometer's noise band 3σ (a controller driven by noise alone moves the roof that much),
    and never less than :data:`MIN_REFERENCE_ACCEL`."""
    band = 3.0 * float(noise_std) if noise_std is not None and math.isfinite(noise_std) else 0.0
    return max(MIN_REFERENCE_ACCEL, band)


def motor_force(stroke: np.ndarray, rel_velocity: np.ndarray, applied: np.ndarray, atmd: Any,
                actuator: str = "force") -> np.ndarray:
    """Force (N) the motor delivers to the slider at each sample (module docstring).

    ``applied`` is the force the plant applied over ``[t_k, t_k+1)`` (N, same sign convention as
    u: > 0 decelerates the relative motion); in ``force`` mode the virtual spring ``kd·stroke``
    and damper ``cd·v_rel`` (Sec. 4.2, made by the motor on the specimen) are added. No inertia term
    is added: with mi in the mass matrix (Eq. 2) the motor's force ``-(u + kd·s + cd·ṡ)`` already
    accelerates both the slider (``md·ẍ_d,abs``) and the screw's rotating parts (``mi·s̈``)
    (:class:`pcatmd_control.config.specimen.SpecimenLimits`)."""
    f = np.asarray(applied, dtype=float)
    if actuator.replace("-", "_") == "force":
        f = f + float(atmd.stiffness) * np.asarray(stroke, float) + float(atmd.damping) * np.asarray(
            rel_velocity, float)
    return f


@dataclass(frozen=True)
class CaseMetrics:
    """Per-case figures (SI units) for m >= 1 ATMDs. RL and J are against the uncontrolled case of
    the same record; the roof's figures are the paper's Table 5, ``floors``/``worst_floor``/``atmds``
    the per-floor view (:meth:`per_floor`).

    ``RL1_pct``/``RL2_pct`` and the ratio criteria are None when the uncontrolled response is
    essentially zero (``reference_ok`` False); ``peak_motor_force_N`` is None when the run gives
    no applied force. Strokes and forces of the roof view are the largest over the ATMDs (J3/J8
    over the largest per-ATMD stroke, J4/J9 over the largest per-ATMD force: Spencer et al. take
    the maximum over actuators).

    Attributes:
        floors: per floor j = 1..N: ``floor``, ``peak_abs_accel``, ``rms_abs_accel`` (m/s²),
            ``peak_drift_m``, ``rms_drift_m`` (m), ``RL1_pct``, ``RL2_pct`` of that floor's
            absolute acceleration against its own uncontrolled one (Eqs. 19-20).
        worst_floor: the floors with the smallest RL1 and RL2 (``RL1_pct``, ``RL1_floor``,
            ``RL2_pct``, ``RL2_floor``); None without a usable reference.
        atmds: per ATMD: ``name``, ``floor``, ``peak_stroke_m``, ``rms_stroke_m`` (m),
            ``peak_force_N``, ``rms_force_N`` (commanded u_i, N), ``peak_motor_force_N``,
            ``rms_motor_force_N`` (N), ``saturated_samples``.
    """

    peak_abs_accel: float
    rms_abs_accel: float
    RL1_pct: float | None
    RL2_pct: float | None
    peak_drift_m: float
    peak_stroke_m: float
    rms_stroke_m: float
    peak_command_force_N: float | None
    rms_command_force_N: float | None
    peak_motor_force_N: float | None
    rms_motor_force_N: float | None
    peak_roof_disp_m: float
    criteria: dict[str, float | None]
    reference_ok: bool = True
    #: Peak |ṡ| (m/s) and peak motor power |F·ṡ| (W; None without a motor force).
    peak_rel_velocity_m_s: float | None = None
    peak_motor_power_W: float | None = None
    floors: tuple[dict[str, Any], ...] = ()
    worst_floor: dict[str, Any] | None = None
    atmds: tuple[dict[str, Any], ...] = ()

    def per_floor(self) -> dict[str, Any]:
        """The per-floor JSON object of the case: the roof's keys (:data:`ROOF_KEYS`),
        ``worst_floor``, ``floors``, ``atmds`` and ``criteria``."""
        out: dict[str, Any] = {k: getattr(self, k) for k in ROOF_KEYS}
        out.update(worst_floor=None if self.worst_floor is None else dict(self.worst_floor),
                   floors=[dict(f) for f in self.floors], atmds=[dict(a) for a in self.atmds],
                   criteria=dict(self.criteria))
        return out


#: The roof's keys of :meth:`CaseMetrics.per_floor` (the Table 5 figures).
ROOF_KEYS = ("peak_abs_accel", "rms_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m",
                       "peak_command_force_N", "peak_motor_force_N", "peak_drift_m")


def _col_rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.asarray(x) ** 2, axis=0))


def _ratio(num: float, den: float) -> float:
    """num/den with 0/0 = 1 (the response is as small as the reference: nothing changed) and
    x/0 = inf refused by the caller's reference check."""
    if den == 0.0:
        return 1.0 if num == 0.0 else math.inf
    return num / den


def _columns(x: np.ndarray) -> list[np.ndarray]:
    """The per-ATMD columns of ``x`` (``(n, m)``; a 1-D array is one ATMD's)."""
    a = np.asarray(x, dtype=float)
    return [a] if a.ndim == 1 else [a[:, i] for i in range(a.shape[1])]


def _motor_full(resp: Response, atmds: Sequence[Any] | None) -> list[np.ndarray] | None:
    """Each ATMD's motor force (N) at every sample: ``resp.motor_force`` when the run gives it
    (NaN = not recorded for that sample: the last one of a run, as the plant reports each force
    one step later), else from ``atmds`` (kd, cd: :func:`motor_force`), else None."""
    if resp.motor_force is not None:
        cols = [np.asarray(c, dtype=float) for c in _columns(resp.motor_force)]
        if not any(c.size and np.any(np.isfinite(c)) for c in cols):
            return None
        return cols
    if atmds is None:
        return None
    if resp.case == "uncontrolled":
        return [np.zeros(resp.force.shape[0]) for _ in atmds]
    return [motor_force(s, v, f, a, "force") for s, v, f, a in zip(
        _columns(resp.stroke), _columns(resp.rel_velocity), _columns(resp.force), atmds, strict=True)]


def _finite_peak(x: np.ndarray) -> float | None:
    """Peak |x| over the samples that have a value (None when none has)."""
    x = np.abs(np.asarray(x, dtype=float))
    ok = np.isfinite(x)
    return float(np.max(x[ok])) if np.any(ok) else None


def _floor_figures(resp: Response, unc: Response, ok: bool) -> list[dict[str, Any]]:
    """Per floor j = 1..N, peak/RMS absolute acceleration and drift and RL1/RL2 (None when the
    reference is not usable)."""
    floors = []
    for j in range(resp.floor_abs_accel.shape[1]):
        acc, acc_u = resp.floor_abs_accel[:, j], unc.floor_abs_accel[:, j]
        floors.append({
            "floor": j + 1,
            "peak_abs_accel": peak(acc), "rms_abs_accel": rms(acc),
            "peak_drift_m": peak(resp.drift[:, j]), "rms_drift_m": rms(resp.drift[:, j]),
            "RL1_pct": rl1(acc, acc_u) if ok else None, "RL2_pct": rl2(acc, acc_u) if ok else None,
        })
    return floors


def _worst_floor(floors: list[dict[str, Any]]) -> dict[str, Any]:
    """The floors where the control does least (smallest RL1, RL2; the higher floor on a tie)."""
    w1 = min(floors, key=lambda f: (f["RL1_pct"], -f["floor"]))
    w2 = min(floors, key=lambda f: (f["RL2_pct"], -f["floor"]))
    return {"RL1_pct": w1["RL1_pct"], "RL1_floor": w1["floor"],
            "RL2_pct": w2["RL2_pct"], "RL2_floor": w2["floor"]}


def case_metrics(resp: Response, unc: Response, weight_N: float, reference_floor: float = 0.0,
                 names: Sequence[str] | None = None, atmds: Sequence[Any] | None = None) -> CaseMetrics:
    """Metrics of one case against the uncontrolled response ``unc`` of the same record, for any
    number of ATMDs: the roof's (Table 5), every floor's and every ATMD's.

    ``reference_floor`` (m/s²): below this uncontrolled peak roof acceleration RL1, RL2 and the
    ratio criteria are None. At 0 (the default) only an identically zero reference is refused.
    ``names``: the ATMDs' names (default ``floor<f>``); ``atmds``: the specimen's ATMDs (kd, cd),
    for the motor force when the run does not give it (None: not given)."""
    if not (np.isfinite(weight_N) and weight_N > 0):
        raise PcatmdError(f"weight_N: must be > 0 N, got {weight_N}")
    for name in ("roof_abs_accel", "drift", "floor_abs_accel", "stroke", "floor_disp"):
        _finite(f"{resp.case}.{name}", getattr(resp, name))
        _finite(f"uncontrolled.{name}", getattr(unc, name))
    # All-NaN force = not known to the caller (servo runs read from the plant alone); partly NaN is bad.
    force = np.asarray(resp.force, dtype=float)
    known = bool(force.size) and not np.all(np.isnan(force))
    if known:
        _finite(f"{resp.case}.force", force)
    unc_peak = peak(unc.roof_abs_accel)
    if reference_floor <= 0.0:
        _nonzero("uncontrolled", unc_peak)
    ok = unc_peak > reference_floor
    roof_unc = unc.floor_disp[:, -1]
    strokes, forces = _columns(resp.stroke), _columns(force)
    stroke_pk, stroke_rms = [peak(s) for s in strokes], [rms(s) for s in strokes]
    force_pk = [peak(f) for f in forces] if known else None
    force_rms = [rms(f) for f in forces] if known else None
    crit: dict[str, float | None] = {
        "J1": _ratio(peak(resp.drift), peak(unc.drift)),
        "J2": _ratio(peak(resp.floor_abs_accel), peak(unc.floor_abs_accel)),
        "J3": _ratio(max(stroke_pk), peak(roof_unc)),
        "J4": max(force_pk) / weight_N if force_pk else None,
        "J6": _ratio(float(np.max(_col_rms(resp.drift))), float(np.max(_col_rms(unc.drift)))),
        "J7": _ratio(float(np.max(_col_rms(resp.floor_abs_accel))),
                     float(np.max(_col_rms(unc.floor_abs_accel)))),
        "J8": _ratio(max(stroke_rms), rms(roof_unc)),
        "J9": max(force_rms) / weight_N if force_rms else None,
    }
    for key in RATIO_CRITERIA:
        if not ok or not math.isfinite(crit[key]):  # type: ignore[arg-type]
            crit[key] = None
    motor_full = _motor_full(resp, atmds)
    motor = None if motor_full is None else [f[np.isfinite(f)] for f in motor_full]
    motor_pk = None if motor is None else [peak(f) for f in motor]
    motor_rms = None if motor is None else [rms(f) for f in motor]
    vel_pk = [_finite_peak(v) for v in _columns(resp.rel_velocity)]
    # Power |F·ṡ| at each sample, over the samples whose motor force is known.
    power_pk = None if motor_full is None else [
        _finite_peak(f * v) for f, v in zip(motor_full, _columns(resp.rel_velocity), strict=True)]
    floors_of = getattr(resp, "floors", None) or (resp.floor_disp.shape[1],) * len(strokes)
    names = list(names) if names is not None else [f"floor{f}" for f in floors_of]
    saturated = tuple(getattr(resp, "saturated_samples", ()) or ())
    per_atmd = tuple({
        "name": names[i], "floor": int(floors_of[i]),
        "peak_stroke_m": stroke_pk[i], "rms_stroke_m": stroke_rms[i],
        "peak_force_N": None if force_pk is None else force_pk[i],
        "rms_force_N": None if force_rms is None else force_rms[i],
        "peak_motor_force_N": None if motor_pk is None else motor_pk[i],
        "rms_motor_force_N": None if motor_rms is None else motor_rms[i],
        "saturated_samples": int(saturated[i]) if i < len(saturated) else 0,
        "peak_rel_velocity_m_s": vel_pk[i],
        "peak_motor_power_W": None if power_pk is None else power_pk[i],
    } for i in range(len(strokes)))
    floors = _floor_figures(resp, unc, ok)
    return CaseMetrics(
        peak_abs_accel=peak(resp.roof_abs_accel),
        rms_abs_accel=rms(resp.roof_abs_accel),
        RL1_pct=rl1(resp.roof_abs_accel, unc.roof_abs_accel) if ok else None,
        RL2_pct=rl2(resp.roof_abs_accel, unc.roof_abs_accel) if ok else None,
        peak_drift_m=peak(resp.drift),
        peak_stroke_m=max(stroke_pk),
        rms_stroke_m=max(stroke_rms),
        peak_command_force_N=max(force_pk) if force_pk else None,
        rms_command_force_N=max(force_rms) if force_rms else None,
        peak_motor_force_N=None if motor_pk is None else max(motor_pk),
        rms_motor_force_N=None if motor_rms is None else max(motor_rms),
        peak_roof_disp_m=peak(resp.floor_disp[:, -1]),
        criteria=crit,
        reference_ok=ok,
        floors=tuple(floors),
        worst_floor=_worst_floor(floors) if ok else None,
        atmds=per_atmd,
        peak_rel_velocity_m_s=max((v for v in vel_pk if v is not None), default=None),
        peak_motor_power_W=None if power_pk is None else max((p for p in power_pk if p is not None),
                                                             default=None),
    )


def record_metrics(responses: Mapping[str, Response], weight_N: float, reference_floor: float = 0.0,
                   names: Sequence[str] | None = None, atmds: Sequence[Any] | None = None
                   ) -> dict[str, CaseMetrics]:
    """:func:`case_metrics` of every case in ``responses`` (which must hold ``uncontrolled``)."""
    if "uncontrolled" not in responses:
        raise PcatmdError("responses: the uncontrolled case is needed as the reference")
    unc = responses["uncontrolled"]
    return {case: case_metrics(r, unc, weight_N, reference_floor, names, atmds)
            for case, r in responses.items()}


#: A motor force held at its limit by a clamp or a saturated motor lands on it to rounding: not beyond.
CLAMP_TOL = {"motor_force": 1e-9, "motor_power": 1e-9}


def limit_violations(metrics: Mapping[str, CaseMetrics], limits: Any) -> list[dict[str, Any]]:
    """Cases whose peak stroke or motor force exceeds the specimen's limits
    (:class:`pcatmd_control.config.specimen.SpecimenLimits`; None = no limit given): one dict per
    violation, ``{case, quantity ('stroke' | 'motor_force'), peak, limit, unit}``."""
    out: list[dict[str, Any]] = []
    if limits is None:
        return out
    for case, m in metrics.items():
        if case == "uncontrolled":
            continue
        checks = (("stroke", m.peak_stroke_m, getattr(limits, "stroke_m", None), "m"),
                  ("motor_force", m.peak_motor_force_N, getattr(limits, "motor_force_n", None), "N"),
                  ("velocity", m.peak_rel_velocity_m_s, getattr(limits, "velocity_m_s", None), "m/s"),
                  ("motor_power", m.peak_motor_power_W, getattr(limits, "power_w", None), "W"))
        for quantity, value, limit, unit in checks:
            tol = CLAMP_TOL.get(quantity, 0.0)
            if value is not None and limit is not None and value > limit * (1 + tol):
                out.append({"case": case, "quantity": quantity, "peak": float(value), "limit": float(limit),
                            "unit": unit})
    return out


#: Said beside the figures of a specimen without limits: a 1.7 m stroke or a 0.5 MN force on the
#: tall building passed without a word (the paper specimen's config gives both limits).
NO_LIMITS = ("no stroke or motor force limit in the config (specimen.atmd.limits): peak stroke and "
             "force are not checked against what the ATMD can bear")
NO_LIMITS_MULTI = ("no stroke or motor force limit for the ATMDs (specimen.atmds.<name>.limits): peak "
                   "strokes and forces are not checked against what the ATMDs can bear")


#: Largest ATMD moving mass (md + mi, all ATMDs) as a fraction of the building's mass said without
#: a word: tuned mass dampers are a few percent (the paper's 5.13 kg on 63.85 kg is 8 %).
MAX_MASS_RATIO = 0.25


def mass_ratio_warning(system: Any) -> str | None:
    """A line when the ATMDs' moving mass (md + mi, kg) exceeds :data:`MAX_MASS_RATIO` of the
    building's (kg): the "damper" is then a second structure, and its RL describe that."""
    building = float(sum(system.building.floor_masses))
    moving = float(sum(a.slider_mass + a.inertial_mass for a in system.atmds))
    if not building > 0 or moving <= MAX_MASS_RATIO * building:
        return None
    return (f"the ATMDs' moving mass md + mi = {moving:.4g} kg is {100 * moving / building:.0f} % of the "
            f"building's {building:.4g} kg (a tuned mass damper is a few percent): the device is "
            "oversized for this building and detuned, so its RL describe another structure")


def limits_missing(limits: Any) -> bool:
    """No limit at all (None, or none of stroke_m, motor_force_n, velocity_m_s, power_w given)."""
    return limits is None or all(getattr(limits, k, None) is None
                                 for k in ("stroke_m", "motor_force_n", "velocity_m_s", "power_w"))


def violation_text(v: Mapping[str, Any]) -> str:
    """One violation as a line: ``pca_atmd: peak stroke 26.96 cm exceeds the specimen's limit ...``."""
    if v["quantity"] == "stroke":
        return (f"{v['case']}: peak stroke {v['peak'] * 100:.2f} cm exceeds the specimen's stroke limit "
                f"{v['limit'] * 100:.2f} cm (specimen.atmd.limits.stroke_m)")
    if v["quantity"] == "velocity":
        return (f"{v['case']}: peak slider velocity {v['peak']:.3f} m/s exceeds the specimen's velocity "
                f"limit {v['limit']:.3f} m/s (specimen.atmd.limits.velocity_m_s)")
    if v["quantity"] == "motor_power":
        return (f"{v['case']}: peak motor power {v['peak']:.1f} W exceeds the specimen's power limit "
                f"{v['limit']:.1f} W (specimen.atmd.limits.power_w)")
    return (f"{v['case']}: peak motor force {v['peak']:.1f} N exceeds the specimen's motor force limit "
            f"{v['limit']:.1f} N (specimen.atmd.limits.motor_force_n)")


def comparison_warnings(played_s: float | None, record_s: float | None, unc_peak: float,
                        floor: float) -> list[str]:
    """Why a record's figures cannot stand beside the paper's Table 5: a run shorter than the
    record (the paper's runs played whole records), or an uncontrolled response below
    ``floor`` (then RL is not computed at all)."""
    out = []
    if played_s is not None and record_s is not None and played_s < record_s - 1e-9:
        out.append(f"played {played_s:.3f} s of the record's {record_s:.2f} s: peaks and RL cover only that "
                   "part and are not comparable with the paper's Table 5 (whole records)")
    if not unc_peak > floor:
        out.append(f"RL1/RL2 not computed: the uncontrolled peak roof acceleration {unc_peak:.3g} m/s² is "
                   f"not above {floor:.3g} m/s² (the accelerometer noise band, at least "
                   f"{MIN_REFERENCE_ACCEL:g} m/s²): there is essentially no response to reduce")
    return out


def worst_over_records(per_record: Iterable[Mapping[str, CaseMetrics]], case: str) -> dict[str, float]:
    """The benchmark's form: each J as its largest value over the records, for one case."""
    worst: dict[str, float] = {}
    for rec in per_record:
        if case not in rec:
            continue
        for key, value in rec[case].criteria.items():
            if value is not None:
                worst[key] = max(worst.get(key, -np.inf), value)
    return worst
