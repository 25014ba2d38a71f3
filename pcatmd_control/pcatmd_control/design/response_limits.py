"""``design.response_limits``: peak stroke and peak force every ATMD keeps, constraints of the
gain design.

Why: with Sec. 4.5's ``J = tr(H·Z0)`` and a small R nothing in J limits an ATMD's stroke or force;
on a tall building J keeps falling as the velocity loops stiffen and the design ends with metres of
stroke and forces near a meganewton that excite the higher modes (README, "Several ATMDs on a tall
building"). This section makes the stroke and the commanded force of every ATMD inequality
constraints of the design (:func:`pcatmd_control.design.gain_design.design_phase_gains`,
:func:`pcatmd_control.design.decentralised_design.design_decentralised_gains`), stated as *peaks* with the
two assumptions a peak needs written next to it:

* the design excitation: the ground acceleration as white noise of one-sided power spectral
  density ``ground_psd_m2_s3`` (G0, (m/s²)²/Hz = m²/s³). The design model is ZOH-discretised with
  the ground acceleration held over each sample Δt (``E`` of Eq. 9), so a white sequence of
  variance ``G0/(2·Δt)`` per sample has that PSD below the Nyquist frequency, and the stationary
  RMS of an output ``y = w·z`` is ``σ = sqrt(G0/(2·Δt) · w·L·wᵀ)`` with L the state covariance of
  Eq. A10 (``Acl·L·Aclᵀ - L + E·Eᵀ = 0``, the same L as in the gradient of J). For ATMD i the
  stroke is ``x_d - x_floor`` and the force its commanded ``u_i = (G·V·z)_i`` (Eq. 12);
* the peak factor ``peak_factor`` (peak / RMS, e.g. Davenport's for a narrow-band response).

The constraints: ``peak_factor · σ_stroke,i <= stroke_peak_m`` and ``peak_factor · σ_force,i <=
force_peak_n`` for every ATMD (either may be left out). Absent section = no constraint: the design
as before (the paper's specimen has none). Pure: no rclpy.

What the hardware delivers (:func:`output_limits`), for any number of ATMDs as the two above:

* ``motor_force_peak_n``: the motor's *whole* force. The motor is the only element between slider
  and floor (no physical spring or dashpot, Sec. 4.2), so from the slider row of Eq. 2
  (``M_s = mi·dᵀd + diag(md, m_s)``, stroke ``s = d·x``): ``md·(ẍ_d + ẍ_g) + mi·s̈ = -(u + kd·s +
  cd·ṡ)``. The motor makes ``f_i = u_i + kd_i·s_i + cd_i·ṡ_i`` (N, the sign convention of u), and
  the inertia term ``mi·s̈`` is already inside it: that part accelerates the screw, coupling and
  rotor, the rest ``md·ẍ_d,abs`` reaches the slider through the nut. ``f_i = w·z`` with
  ``w = kd_i·stroke_row + cd_i·rel_velocity_row + e_i·G·V`` (an output with feed-through, as u_i);
* ``velocity_peak_m_s``: the slider's speed relative to its floor ``ṡ_i`` (m/s; the motor turns at
  ``2π·ṡ/lead``);
* the motor's power ``|f_i·ṡ_i|`` is a product of two outputs, not an output of the linear loop:
  it has no RMS constraint here and is checked in every simulation (``specimen.atmd.limits.power_w``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pcatmd_control.config.robustness_config import finite_number
from pcatmd_control.errors import ConfigError

SECTION = "design.response_limits"
#: Plausibility bounds: a stroke of 0.1 mm .. 100 m, a force of 1 mN .. 1 GN, a peak factor
#: 1 .. 10 (a Gaussian process's expected peak over any realistic duration is 2..5 times its RMS),
#: G0 up to 100 m²/s³ (far above any earthquake's).
STROKE_RANGE_M = (1e-4, 100.0)
FORCE_RANGE_N = (1e-3, 1e9)
PEAK_FACTOR_RANGE = (1.0, 10.0)
GROUND_PSD_MAX_M2_S3 = 100.0
VELOCITY_RANGE_M_S = (1e-4, 100.0)
KEYS = ("stroke_peak_m", "force_peak_n", "motor_force_peak_n", "velocity_peak_m_s", "peak_factor",
        "ground_psd_m2_s3")
#: The limited quantities (at least one is given).
LIMITED = ("stroke_peak_m", "force_peak_n", "motor_force_peak_n", "velocity_peak_m_s")


@dataclass(frozen=True)
class ResponseLimits:
    """Peak stroke and force every ATMD may reach under a stated design excitation (module docstring).

    Attributes:
        stroke_peak_m: largest peak stroke ``|x_d - x_floor|`` of every ATMD (m); None = no limit.
        force_peak_n: largest peak commanded force ``|u_i|`` of every ATMD (N); None = no limit.
        peak_factor: peak / RMS assumed for all (-).
        ground_psd_m2_s3: one-sided PSD G0 of the white design ground acceleration (m²/s³).
        motor_force_peak_n: largest peak of the motor's whole force ``|u_i + kd_i·s_i + cd_i·ṡ_i|``
            (N, module docstring); None = no limit.
        velocity_peak_m_s: largest peak slider velocity relative to its floor ``|ṡ_i|`` (m/s);
            None = no limit.
    """

    stroke_peak_m: float | None
    force_peak_n: float | None
    peak_factor: float
    ground_psd_m2_s3: float
    motor_force_peak_n: float | None = None
    velocity_peak_m_s: float | None = None

    def __post_init__(self) -> None:
        if all(getattr(self, k) is None for k in LIMITED):
            raise ConfigError(f"{SECTION}: give at least one of {', '.join(LIMITED)}")
        checks = (("stroke_peak_m", STROKE_RANGE_M, " m"), ("force_peak_n", FORCE_RANGE_N, " N"),
                  ("motor_force_peak_n", FORCE_RANGE_N, " N"),
                  ("velocity_peak_m_s", VELOCITY_RANGE_M_S, " m/s"),
                  ("peak_factor", PEAK_FACTOR_RANGE, ""))
        for name, (lo, hi), unit in checks:
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"{SECTION}.{name}: must be in [{lo:g}, {hi:g}]{unit}, got {v!r}")
        g = self.ground_psd_m2_s3
        if not (math.isfinite(g) and 0 < g <= GROUND_PSD_MAX_M2_S3):
            raise ConfigError(f"{SECTION}.ground_psd_m2_s3: must be in (0, {GROUND_PSD_MAX_M2_S3:g}] m²/s³, "
                              f"got {g!r}")

    @property
    def stroke_rms_m(self) -> float | None:
        """The RMS stroke allowed, ``stroke_peak_m / peak_factor`` (m)."""
        return None if self.stroke_peak_m is None else self.stroke_peak_m / self.peak_factor

    @property
    def force_rms_n(self) -> float | None:
        """The RMS force allowed, ``force_peak_n / peak_factor`` (N)."""
        return None if self.force_peak_n is None else self.force_peak_n / self.peak_factor

    def rms(self, name: str) -> float | None:
        """The RMS allowed of limit ``name`` (one of :data:`LIMITED`): its peak / ``peak_factor``."""
        v = getattr(self, name)
        return None if v is None else v / self.peak_factor

    def excitation_scale(self, dt: float) -> float:
        """``sqrt(G0/(2·Δt))`` (m/s²): the RMS per sample of the held white ground acceleration
        whose one-sided PSD is G0; multiplies the unit-input response ``sqrt(w·L·wᵀ)``."""
        return math.sqrt(self.ground_psd_m2_s3 / (2.0 * dt))

    def as_dict(self) -> dict[str, float | None]:
        out: dict[str, float | None] = {
            "stroke_peak_m": self.stroke_peak_m, "force_peak_n": self.force_peak_n,
            "peak_factor": self.peak_factor, "ground_psd_m2_s3": self.ground_psd_m2_s3,
            "stroke_rms_m": self.stroke_rms_m, "force_rms_n": self.force_rms_n}
        # The hardware keys only when given: a config without them keeps its JSON as it was.
        for k in ("motor_force_peak_n", "velocity_peak_m_s"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
                out[k.replace("_peak_", "_rms_")] = self.rms(k)
        return out


def response_limits_from_parameters(params: Mapping[str, Any],
                                    prefix: str = "specimen") -> ResponseLimits | None:
    """``specimen.design.response_limits.*`` -> :class:`ResponseLimits`, or None when absent.

    ``peak_factor`` and ``ground_psd_m2_s3`` are required once the section is there (a limit
    without its excitation and peak factor is not a number anyone can check), and at least one of
    ``stroke_peak_m``, ``force_peak_n``.

    Raises:
        ConfigError: an unknown or missing key, a non-number, a value out of range; one line naming
            the key as written in the file.
    """
    head = f"{prefix}.{SECTION}"
    if head in params:
        raise ConfigError(f"{head}: expected a mapping with {', '.join(KEYS)}, got {params[head]!r}")
    found: dict[str, float] = {}
    for key, value in params.items():
        if not key.startswith(head + "."):
            continue
        name = key[len(head) + 1:]
        if name not in KEYS:
            raise ConfigError(f"{key}: unknown key (expected one of {', '.join(KEYS)})")
        found[name] = finite_number(value, key)
    if not found:
        return None
    for k in ("peak_factor", "ground_psd_m2_s3"):
        if k not in found:
            raise ConfigError(f"{head}.{k}: missing key (a peak limit needs its peak factor and its "
                              "design excitation)")
    try:
        return ResponseLimits(stroke_peak_m=found.get("stroke_peak_m"),
                              force_peak_n=found.get("force_peak_n"), peak_factor=found["peak_factor"],
                              ground_psd_m2_s3=found["ground_psd_m2_s3"],
                              motor_force_peak_n=found.get("motor_force_peak_n"),
                              velocity_peak_m_s=found.get("velocity_peak_m_s"))
    except ConfigError as err:
        raise ConfigError(f"{prefix}.{err}") from None


def output_limits(specimen: Any, model: Any = None) -> tuple[Any, ...]:
    """The RMS limits of ``design.response_limits`` as constraints of the gain design, per ATMD in
    the model's order: its stroke, its commanded force u_i, the motor's whole force
    ``u_i + kd_i·s_i + cd_i·ṡ_i`` and its slider velocity ṡ_i, each that is given (none without
    the section). Each is ``sqrt(G0/(2Δt))·sqrt(w·L·wᵀ) <= peak / peak_factor`` (m, N, m/s) with L
    of Eq. A10 (:class:`pcatmd_control.design.output_feedback.OutputLimit`).

    Args:
        specimen: a :class:`pcatmd_control.config.specimen.Specimen` (one ATMD or several).
        model: its :class:`pcatmd_control.model.complete_model.CompleteModel`, if already built.
    """
    import numpy as np

    from pcatmd_control.design.output_feedback import OutputLimit

    lim = specimen.design.response_limits
    if lim is None:
        return ()
    model = model or specimen.complete_model()
    sm = model.structure
    m = model.n_atmds
    names = getattr(specimen, "names", None) or [f"floor{a.floor}" for a in specimen.system.atmds]
    scale = lim.excitation_scale(specimen.dt)

    def on_states(row: np.ndarray) -> np.ndarray:
        out = np.zeros(model.n_states)
        out[: sm.n_states] = row
        return out

    out = []
    for i, name in enumerate(names):
        a = specimen.system.atmds[i]
        if lim.stroke_rms_m is not None:
            out.append(OutputLimit(f"stroke {name}", on_states(sm.stroke_row(i)), scale, lim.stroke_rms_m))
        if lim.force_rms_n is not None:
            out.append(OutputLimit(f"force {name}", np.zeros(model.n_states), scale, lim.force_rms_n,
                                   feedthrough=np.eye(m)[i]))
        motor = lim.rms("motor_force_peak_n")
        if motor is not None:
            row = float(a.stiffness) * sm.stroke_row(i) + float(a.damping) * sm.relative_velocity_row(i)
            out.append(OutputLimit(f"motor force {name}", on_states(row), scale, motor,
                                   feedthrough=np.eye(m)[i]))
        vel = lim.rms("velocity_peak_m_s")
        if vel is not None:
            out.append(OutputLimit(f"velocity {name}", on_states(sm.relative_velocity_row(i)), scale, vel))
    return tuple(out)
