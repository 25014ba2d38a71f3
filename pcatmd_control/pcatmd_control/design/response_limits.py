"""``design.response_limits``: peak stroke and peak force every ATMD keeps, constraints of the
gain design (issue 11).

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
KEYS = ("stroke_peak_m", "force_peak_n", "peak_factor", "ground_psd_m2_s3")


@dataclass(frozen=True)
class ResponseLimits:
    """Peak stroke and force every ATMD may reach under a stated design excitation (module docstring).

    Attributes:
        stroke_peak_m: largest peak stroke ``|x_d - x_floor|`` of every ATMD (m); None = no limit.
        force_peak_n: largest peak commanded force ``|u_i|`` of every ATMD (N); None = no limit.
        peak_factor: peak / RMS assumed for both (-).
        ground_psd_m2_s3: one-sided PSD G0 of the white design ground acceleration (m²/s³).
    """

    stroke_peak_m: float | None
    force_peak_n: float | None
    peak_factor: float
    ground_psd_m2_s3: float

    def __post_init__(self) -> None:
        if self.stroke_peak_m is None and self.force_peak_n is None:
            raise ConfigError(f"{SECTION}: give stroke_peak_m, force_peak_n or both")
        checks = (("stroke_peak_m", STROKE_RANGE_M, " m"), ("force_peak_n", FORCE_RANGE_N, " N"),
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

    def excitation_scale(self, dt: float) -> float:
        """``sqrt(G0/(2·Δt))`` (m/s²): the RMS per sample of the held white ground acceleration
        whose one-sided PSD is G0; multiplies the unit-input response ``sqrt(w·L·wᵀ)``."""
        return math.sqrt(self.ground_psd_m2_s3 / (2.0 * dt))

    def as_dict(self) -> dict[str, float | None]:
        return {"stroke_peak_m": self.stroke_peak_m, "force_peak_n": self.force_peak_n,
                "peak_factor": self.peak_factor, "ground_psd_m2_s3": self.ground_psd_m2_s3,
                "stroke_rms_m": self.stroke_rms_m, "force_rms_n": self.force_rms_n}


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
                              ground_psd_m2_s3=found["ground_psd_m2_s3"])
    except ConfigError as err:
        raise ConfigError(f"{prefix}.{err}") from None
